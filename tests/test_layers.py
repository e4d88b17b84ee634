"""The package's layers, read from the code's own imports: no module imports a higher layer (lazy imports
inside functions count too), and the peers' packages are imported by the peer modules alone."""

import ast
import builtins
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent / "winjax"
# Lowest first: a module may import its own layer and those below it.
LAYERS = (
    (
        "scene, physics and the shared checks",
        (
            "winjax.scene",
            "winjax.physics",
            "winjax.types",
            "winjax.runtime",
            "winjax.checks",
            "winjax.interrupts",
        ),
    ),
    ("env", ("winjax.env", "winjax.viz")),
    ("demos and ppo", ("winjax.demos", "winjax.ppo")),
    ("web pages", ("winjax.web",)),
    # The result schema imports nothing of winjax: the experiments and the peers write through it.
    (
        "experiments, peers and the result schema",
        ("winjax.experiments", "winjax.peers", "winjax.bench.provenance"),
    ),
    ("benchmarks", ("winjax.bench",)),
    ("cli", ("winjax.cli", "winjax.train_cli", "winjax.__main__", "winjax")),
)
# (importing module, imported module): upward imports still to be removed. Keep it short.
KNOWN_EXCEPTIONS: frozenset[tuple[str, str]] = frozenset()
PEER_PACKAGES = ("brax", "pybullet", "pybullet_data", "stable_baselines3")


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _imports(source: str) -> set[str]:
    """Every module ``source`` imports, anywhere in it (``from pkg import name``: ``pkg.name`` where that is
    a module, else ``pkg``)."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in MODULES else node.module)
    return out


def _layer(module: str) -> int:
    """The layer of the longest prefix of ``module`` that `LAYERS` names."""
    best, depth = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and p.count(".") > depth:
                best, depth = i, p.count(".")
    if best is None:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS in {__file__}")
    return best


def test_every_module_has_a_layer_and_imports_none_above_it():
    upward = set()
    for module, path in MODULES.items():
        for target in _imports(path.read_text()):
            if target.split(".")[0] == "winjax" and _layer(target) > _layer(module):
                upward.add((module, target))
    described = [
        f"{m} ({LAYERS[_layer(m)][0]}) imports {t} ({LAYERS[_layer(t)][0]})"
        for m, t in sorted(upward - KNOWN_EXCEPTIONS)
    ]
    assert not described, "imports from a lower layer to a higher one:\n" + "\n".join(described)
    assert not KNOWN_EXCEPTIONS - upward, f"exceptions no longer needed: {sorted(KNOWN_EXCEPTIONS - upward)}"


def test_the_layering_check_sees_lazy_imports():
    # What the env-to-ppo arrow of the brax adapter looked like: an import inside a function.
    found = _imports("def settings():\n    from winjax.ppo.networks import ACTIVATIONS\n")
    assert found == {"winjax.ppo.networks"} and _layer("winjax.ppo.networks") > _layer("winjax.env.core")
    assert _imports("from winjax import peers\nimport jax") == {"winjax.peers", "jax"}


def test_only_the_peer_modules_import_the_peers_packages():
    offenders = [
        f"{module} imports {target}"
        for module, path in MODULES.items()
        if not module.startswith("winjax.peers.")
        for target in sorted(_imports(path.read_text()))
        if target.split(".")[0] in PEER_PACKAGES
    ]
    assert not offenders, offenders


def test_a_missing_extra_is_one_line_naming_it(monkeypatch):
    from winjax import peers

    real_import = builtins.__import__

    def without_pybullet(name, *args, **kwargs):
        if name.split(".")[0] in ("pybullet", "pybullet_data"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "winjax.peers.pybullet", raising=False)
    monkeypatch.setattr(builtins, "__import__", without_pybullet)
    with pytest.raises(ImportError) as e:
        peers.load("pybullet")
    text = str(e.value)
    assert "\n" not in text and text.startswith(
        "the pybullet peer needs the 'peers' extra (pip install 'winjax[peers]'): no module named "
    )
    monkeypatch.undo()
    # An ImportError that is no missing extra (here: no such peer module) is left as it is.
    monkeypatch.setitem(peers.EXTRAS, "nowhere", ("peers", ("numpy",)))
    with pytest.raises(ModuleNotFoundError, match="winjax.peers.nowhere"):
        peers.load("nowhere")
