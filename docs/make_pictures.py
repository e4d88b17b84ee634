"""Regenerates the README's pictures with the project's own code.

    python docs/make_pictures.py scene                 # docs/scene.png (overview and close-up cameras)
    python docs/make_pictures.py policy                # trains M1 (quick preset, 128 envs) to the
                                                       # success threshold, then docs/policy.gif
    python docs/make_pictures.py policy --checkpoint out/docs-policy   # only the GIF, from a run
    python docs/make_pictures.py curves                # the README's M1 and M2 quick-preset curves:
                                                       # docs/quick_m1_curve.png, docs/quick_m2_curve.png

The policy run is ``winjax train --preset quick --set ppo.num_envs=128 ppo.num_updates=300
run.budget_minutes=none run.patience=2 run.eval_episodes=32 --out out/docs-policy`` (about 6 minutes of
training on a 2-core CPU); the GIF is one episode of its deterministic policy from a fixed start,
rendered by `winjax.viz` from the overview and close-up cameras side by side.
"""

from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
POLICY_RUN = [
    "train",
    "--preset",
    "quick",
    "--no-progress",
    "--set",
    "ppo.num_envs=128",
    "ppo.num_updates=300",
    "run.budget_minutes=none",
    "run.patience=2",
    "run.eval_episodes=32",
]


def scene(out: str) -> None:
    from winjax.cli import main

    main(["render", "--out", out, "--cameras", "overview", "closeup"])


def policy_gif(checkpoint: str, out: str, seed: int, every: int, size: int) -> dict:
    import jax
    import numpy as np

    from winjax.env import core
    from winjax.ppo.checkpoint import load_checkpoint
    from winjax.viz import Renderer, save_video

    ck = load_checkpoint(checkpoint)
    env = ck.make_env()
    act = ck.policy(0)
    step = jax.jit(lambda s, a: core.step(env, s, a))
    state = env.reset(jax.random.key(seed))
    frames, events = [], {"picked": None, "installed": None, "collided": None}
    with Renderer(env, size, int(size * 4 / 3)) as r:
        for t in range(env.config.max_steps):
            if t % every == 0:
                frames.append(np.concatenate([r.frame(state, "overview"), r.frame(state, "closeup")], axis=1))
            state = step(state, act(state.obs))
            for name, flag in (
                ("picked", state.task.grasped),
                ("installed", state.task.installed),
                ("collided", state.task.collided),
            ):
                if events[name] is None and bool(flag):
                    events[name] = t + 1
            if bool(state.done):
                break
        hold = np.concatenate([r.frame(state, "overview"), r.frame(state, "closeup")], axis=1)
    frames += [hold] * 15  # rest on the last frame
    save_video(out, frames, fps=20)
    return {"steps": t + 1, **events, "frames": len(frames)}


def curves() -> int:
    """The README's main command (M2 with the bundled demos) and its M1 twin; copies their eval curves."""
    import shutil

    from winjax.cli import main as winjax_main

    for name, extra in (("m1", []), ("m2", ["--demos", "demos/"])):
        out = os.path.join("out", f"docs-quick-{name}")
        code = winjax_main(["train", "--preset", "quick", "--no-progress", *extra, "--out", out])
        if code:
            return code
        shutil.copyfile(os.path.join(out, "eval_curve.png"), os.path.join(HERE, f"quick_{name}_curve.png"))
        print(f"wrote docs/quick_{name}_curve.png")
    return 0


def main(argv=None) -> int:
    from winjax.runtime import prepare_jax_runtime

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=("scene", "policy", "curves"))
    p.add_argument("--checkpoint", default=None, help="render this run instead of training one")
    p.add_argument("--train-out", default=os.path.join("out", "docs-policy"))
    p.add_argument("--seed", type=int, default=7, help="the episode's start state")
    p.add_argument("--every", type=int, default=3, help="render every k-th control step")
    p.add_argument("--size", type=int, default=240, help="frame height in pixels")
    args = p.parse_args(argv)
    prepare_jax_runtime()
    if args.what == "scene":
        scene(os.path.join(HERE, "scene.png"))
        return 0
    if args.what == "curves":
        return curves()
    checkpoint = args.checkpoint
    if checkpoint is None:
        from winjax.cli import main as winjax_main

        code = winjax_main([*POLICY_RUN, "--out", args.train_out])
        if code:
            return code
        checkpoint = args.train_out
    info = policy_gif(checkpoint, os.path.join(HERE, "policy.gif"), args.seed, args.every, args.size)
    print(f"wrote docs/policy.gif: {info}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
