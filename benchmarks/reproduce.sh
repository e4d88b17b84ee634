#!/usr/bin/env bash
# The commands behind every published result (benchmarks/results/index.json), by device.
#
#   bash benchmarks/reproduce.sh cpu     # a 2-core x86-64 CPU: pip install -e ".[peers]" first
#   bash benchmarks/reproduce.sh h100    # one H100: pip install -e ".[cuda,brax]" first
#   bash benchmarks/reproduce.sh h200    # one H200: pip install -e ".[cuda,brax]" first
#
# Each command writes under runs/ (ignored by git). Publishing one is a deliberate copy:
#   winjax bench publish runs/env_c_cpu.json env_c_cpu --replace
# then cite the result from docs/ (tests/test_results.py checks both). A test also checks that every
# published command is here, word for word.
set -euo pipefail
device=${1:?"which device: cpu, h100 or h200"}

cpu() {
  winjax bench convergence --preset shaped-cpu-peers --seed 0 --pybullet-budget-s 900 --out runs/cpu_peers_shaped
  winjax bench convergence --preset paper-task-curriculum-cpu --out runs/curriculum_cpu --no-progress
  winjax bench convergence --preset paper-task-curriculum-cpu --strategies recompute+dapg+reset@paced,recompute+dapg+reset@paced-dapg,recompute+dapg+reset@paced-loose --out runs/curriculum_variants_cpu --no-progress
  winjax bench convergence --preset paper-task-curriculum-cpu --strategies recompute+dapg+reset@paced,recompute+dapg+reset@paced-motion --out runs/curriculum_motion_cpu --no-progress
  winjax bench convergence --preset paper-task-curriculum-cpu --strategies recompute+dapg+reset@paced,recompute+dapg+reset@paced-all --seeds 4 --max-agents 12 --out runs/curriculum_all4_cpu --no-progress
  winjax bench convergence --preset paper-task-curriculum-cpu --strategies recompute+dapg+reset@paced-all,recompute+dapg+reset@paced-all-slow --seeds 4 --max-agents 12 --out runs/curriculum_slow_cpu --no-progress
  winjax bench convergence --preset paper-task-fidelity --backend c --seeds 2 --budget-updates 120 --budget-minutes 60 --no-peers --no-progress --out runs/fidelity
  winjax bench convergence --preset paper-task-fidelity --backend c --demos none --seeds 4 --budget-updates 120 --budget-minutes 60 --set env.action_scale=4 --set env.pickup_threshold=0.2 --set env.window_xy_range=0 --set env.window_yaw_range=0 --set env.target_xyz_range=0 --set env.target_yaw_range=0 --set env.joint_noise=0 --no-peers --no-progress --out runs/fidelity_relaxed
  winjax bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 3 --strategies recompute+dapg+reset@paced-all-slow --eval-every 50 --budget-minutes 50 --no-peers --no-progress --out runs/curriculum_long_cpu
  winjax bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --strategies recompute+dapg+reset@paced-all-slow,recompute+dapg+reset@paced-all-slow-wide --budget-updates 300 --eval-every 50 --budget-minutes 25 --no-peers --no-progress --out runs/curriculum_wide_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --n-values 500 --strategies reset@paced-all-slow,reset@paced-all-slow-g997,recompute+dapg+reset@paced-all-slow,recompute+dapg+reset@paced-all-slow-g997 --budget-updates 250 --eval-every 125 --budget-minutes 30 --no-peers --no-progress --out runs/curriculum_rows_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --n-values 500 --strategies reset@paced-all-slow,recompute+dapg+reset@paced-all-slow --budget-updates 200 --eval-every 100 --budget-minutes 25 --no-peers --no-progress --out runs/picked_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --n-values 500 --strategies recompute+dapg+reset@paced-all-slow,recompute+dapg+reset@paced-all-slow-long --budget-updates 250 --eval-every 125 --budget-minutes 25 --no-peers --no-progress --out runs/curriculum_long_pace_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --n-values 500 --strategies recompute+dapg+reset@paced-all-slow,recompute+dapg+reset@paced-all-slow-long --budget-updates 250 --eval-every 125 --budget-minutes 25 --no-peers --no-progress --set env.grasp=hold --out runs/curriculum_hold_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --n-values 500 --strategies recompute+dapg+reset@paced-all-slow-long --budget-updates 500 --eval-every 250 --budget-minutes 40 --no-peers --no-progress --set env.grasp=hold --out runs/curriculum_hold_long_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --n-values 500 --strategies recompute+dapg+reset@paced-all-slow-long-recent --budget-updates 500 --eval-every 250 --budget-minutes 40 --no-peers --no-progress --set env.grasp=hold --out runs/curriculum_hold_recent_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --n-values 500 --strategies recompute+dapg+reset@paced-all-slow-long-own --budget-updates 500 --eval-every 250 --budget-minutes 40 --no-peers --no-progress --set env.grasp=hold --out runs/curriculum_hold_own_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed --budget-updates 500 --eval-every 100 --budget-minutes 40 --no-peers --no-progress --out runs/rt_cpu128b
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-strict --budget-updates 500 --eval-every 100 --budget-minutes 40 --no-peers --no-progress --out runs/rt_strict
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-slow-forward --budget-updates 500 --eval-every 100 --budget-minutes 40 --no-peers --no-progress --out runs/rt_fwd
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed --budget-updates 500 --eval-every 100 --budget-minutes 40 --no-peers --no-progress --set env.observation=targets --out runs/rt_targets
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target,recompute+dapg+reset@retimed-target-own,recompute+dapg+reset@retimed-target-long,recompute+dapg+reset@retimed-target-panel --budget-updates 400 --eval-every 100 --budget-minutes 45 --no-peers --no-progress --out runs/arms_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target,recompute+dapg+reset@retimed-target-wide --budget-updates 300 --eval-every 100 --budget-minutes 25 --no-peers --no-progress --out runs/wide_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-wide,recompute+dapg+reset@retimed-target-wide-long --budget-updates 500 --eval-every 100 --budget-minutes 22 --no-peers --no-progress --out runs/wide_long_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 7,8 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target,recompute+dapg+reset@retimed-target-gated --budget-updates 300 --eval-every 50 --budget-minutes 40 --no-peers --no-progress --out runs/gated_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 8 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-gated,recompute+dapg+reset@retimed-target-wide-gated --budget-updates 300 --eval-every 50 --budget-minutes 30 --no-peers --no-progress --out runs/wide_gated_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 2,8 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-gated,recompute+dapg+reset@retimed-target-panel-gated --n-values 3000 --budget-updates 300 --eval-every 50 --budget-minutes 40 --no-peers --no-progress --out runs/panel_gated
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 8 --seeds 3 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-gated,recompute+dapg+reset@retimed-target-replay-gated --n-values 3000 --budget-updates 300 --eval-every 50 --budget-minutes 40 --no-peers --no-progress --out runs/replay_gated
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 2,8 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-gated,recompute+dapg+reset@retimed-target-widen --n-values 3000 --budget-updates 300 --eval-every 50 --budget-minutes 45 --no-peers --no-progress --out runs/widen_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 0,2,8 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-widen,recompute+dapg+reset@retimed-target-widen-g997 --n-values 3000 --budget-updates 300 --eval-every 50 --budget-minutes 60 --no-peers --no-progress --out runs/widen_g997_cpu
  python -m winjax.cli bench convergence --preset paper-task-strategies --backend c --demos 2,8 --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-widen,recompute+dapg+reset@retimed-target-widen-replay --n-values 3000 --budget-updates 300 --eval-every 50 --budget-minutes 70 --no-peers --no-progress --out runs/widen_replay_cpu
  python -m winjax.bench.soak --num-envs 64 --updates 2000 --out runs/soak_cpu.json
  python -m winjax.bench.pickups --sigma 0.3 --back 300 --after 60 --envs 64 --out runs/pickups_cpu.json
  python -m winjax.bench.pickups --sigma 0.3 --back 300 --after 60 --envs 64 --weld-solref 0.1 1 --out runs/pickups_soft_cpu.json
  python -m winjax.bench.pickups --sigma 0.3 --back 300 --after 60 --envs 64 --grasp hold --out runs/pickups_hold.json
  python -m winjax.bench.pickups --sigma 0.3 --back 300 --after 600 --envs 32 --grasp hold --out runs/pickups_carry_hold.json
  python -m winjax.bench.pickups --sigma 0.3 --back 300 --after 600 --envs 32 --grasp snap --out runs/pickups_carry_snap.json
  python -m winjax.bench.recorder_latency --seconds 30 --out runs/recorder_latency_cpu_1.json
  python benchmarks/env_throughput.py --backend c --batch 1 16 64 256 --out runs/env_c_cpu.json
  python benchmarks/env_throughput.py --backend mjx --impl jax --batch 64 --steps 20 --reps 5 --out runs/env_mjx_jax_cpu.json
  python benchmarks/train_throughput.py --backend c --num-envs 16 64 --max-steps 200 --reps 4 --out runs/train_c_cpu.json
  python benchmarks/exploration.py --episodes 256 --out runs/exploration_cpu.json
  python benchmarks/backend_agreement.py --envs 32 --noise 0.3 --horizon 600 --backends c,jax --out runs/backend_agreement_cpu.json
  # The learner under three shapings, 6 seeds each (same lane seeds)
  python benchmarks/tune_learner.py --backend c --updates 400 --seeds 6 --lr 1e-3 --rotation-shaping 0 --target-shaping 1 --out runs/tune_distance_shaped_cpu.json
  python benchmarks/tune_learner.py --backend c --updates 400 --seeds 6 --lr 1e-3 --rotation-shaping 1 --target-shaping 1 --out runs/tune_angle_shaped_cpu.json
  python benchmarks/tune_learner.py --backend c --updates 400 --seeds 6 --lr 1e-3 --rotation-shaping 1 --target-shaping 3 --out runs/tune_shaped_cpu.json
  # The episode time limit, 4 seeds each
  python benchmarks/tune_learner.py --backend c --updates 400 --seeds 4 --lr 1e-3 --rotation-shaping 0 --target-shaping 1 --max-steps 200 --out runs/tune_max_steps200_shaped_cpu.json
  python benchmarks/tune_learner.py --backend c --updates 400 --seeds 4 --lr 1e-3 --rotation-shaping 0 --target-shaping 1 --max-steps 300 --out runs/tune_max_steps300_shaped_cpu.json
}

h100() {
  # The paper's task: its protocol, and the reset curriculum without and with demo rows (--out as recorded)
  python -m winjax.cli bench convergence --preset paper-task --budget-minutes 9 --out /root/out/papertask --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 3 --n-values 500 --strategies reset@paced-all-slow,reset@paced-all-slow-wide,recompute+dapg+reset@paced-all-slow,recompute+dapg+reset@paced-all-slow-g997 --budget-minutes 6.5 --out /root/out/strategies --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 3 --n-values 500 --strategies recompute+dapg+reset@paced-all-slow,recompute+dapg+reset@paced-all-slow-long --budget-minutes 6.5 --out /root/out/pace --no-progress
  # A long run: compilations and memory over 1,000 updates of 65,536 envs
  python -m winjax.bench.soak --preset gpu --impl warp --num-envs 65536 --updates 1000 --unroll-length 8 --eval-every 100 --out /root/out/soak/soak_gpu.json
  python benchmarks/convergence.py --preset shaped-strategies --budget-minutes 5 --no-peers --no-solo --out runs/strategies_shaped_h100
  python benchmarks/convergence.py --preset shaped-n-sweep --budget-minutes 6 --no-solo --no-peers --out runs/full_shaped_h100
  python benchmarks/convergence.py --preset shaped-protocol --solo-only --seed 0 --out runs/solo_shaped_h100
  python benchmarks/convergence.py --preset shaped-protocol --impl jax --solo-only --with-brax --out runs/solo_brax_shaped_h100
  python benchmarks/env_throughput.py --backend mjx --impl warp --batch 16384 65536 --out runs/env_mjx_warp_h100.json
  python benchmarks/env_throughput.py --backend mjx --impl jax --batch 16384 --steps 50 --reps 3 --out runs/env_mjx_jax_h100.json
  python benchmarks/train_throughput.py --backend mjx --impl warp --num-envs 16384 65536 --reps 2 --no-rollout --no-brax --out runs/train_mjx_warp_h100.json
  python benchmarks/train_throughput.py --backend mjx --impl warp --num-envs 4096 --out runs/train_mjx_warp_brax_h100.json
  python benchmarks/eval_cost.py --agents 110 --episodes 32 --steps 200 --reps 1 --graph-modes default WARP_STAGED --out runs/eval_cost_h100.json
  python benchmarks/tune_learner.py --backend mjx --impl warp --updates 400 --seeds 8 --lr 1e-3 --log-std -0.5 -1.0 --ent-coef 0 0.003 --rotation-shaping 0 --target-shaping 1 --warp-njmax 256 --out runs/tune_njmax256_shaped_h100.json
}

h200() {
  # The paper's task: M1 against the paper's M2, and the curriculum at its budget (--out as recorded)
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 3 --strategies paper,recompute+dapg+reset@paced-all-slow,recompute+dapg+reset@paced-all-slow-wide --budget-minutes 5.5 --out /root/out/strategies --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 2 --strategies recompute+dapg+reset@paced-all,recompute+dapg+reset@paced-all-slow --budget-minutes 1.5 --out /root/out/curric --no-progress
  python -m winjax.cli bench convergence --preset paper-task-n-sweep --seeds 2 --budget-minutes 5.5 --out /root/out/nsweep --no-progress
  python -m winjax.cli bench convergence --preset paper-task-fidelity --out /root/out/fidelity --budget-minutes 5 --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 2 --n-values 500 --strategies recompute+dapg+reset@paced-all-slow-long,recompute+dapg+reset@paced-all-slow-long-recent,recompute+dapg+reset@paced-all-slow-long-own --budget-minutes 6.5 --out /root/out/recent --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 2 --demo-retime 1 --strategies paper,recompute+dapg+reset@retimed,recompute+dapg+reset@retimed-strict,recompute+dapg+reset@retimed-slow-forward --budget-minutes 6.5 --out /root/out/rt --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 5 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target --budget-minutes 5 --out /root/out/tgt --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target,recompute+dapg+reset@retimed-target-wide,recompute+dapg+reset@retimed-target-own,recompute+dapg+reset@retimed-target-panel --budget-minutes 7 --out /root/out/wide --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 3 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target,recompute+dapg+reset@retimed-target-wide --eval-every 50 --budget-minutes 7.6 --budget-updates 3000 --out /root/out/long --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target,recompute+dapg+reset@retimed-target-gated,recompute+dapg+reset@retimed-target-wide-gated --n-values 3000 --budget-updates 3000 --eval-every 25 --budget-minutes 6 --out /root/out/gated --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target --budget-updates 200 --eval-every 50 --no-solo --no-peers --out /root/out/s128x32 --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 2 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target --set ppo.num_envs=256 --set ppo.unroll_length=16 --budget-updates 200 --eval-every 50 --no-solo --no-peers --out /root/out/s256x16 --no-progress
  python -m winjax.cli bench convergence --preset paper-task-strategies --seeds 3 --demo-retime 1 --strategies recompute+dapg+reset@retimed-target-gated,recompute+dapg+reset@retimed-target-widen --n-values 3000 --budget-updates 800 --eval-every 25 --budget-minutes 7.7 --no-solo --no-peers --out /root/out/widen --no-progress
  python benchmarks/train_throughput.py --backend mjx --impl warp --num-envs 16384 --out runs/train_mjx_warp_brax_h200.json
  python benchmarks/tune_learner.py --backend mjx --impl warp --updates 400 --seeds 8 --lr 1e-3 --log-std -0.5 -1.0 --ent-coef 0 0.003 --rotation-shaping 0 --target-shaping 1 --warp-njmax 64 --out runs/tune_njmax64_shaped_h200.json
}

case "$device" in
  cpu | h100 | h200) set -x; "$device" ;;
  *) echo "reproduce.sh: unknown device '$device' (cpu, h100 or h200)" >&2; exit 2 ;;
esac
