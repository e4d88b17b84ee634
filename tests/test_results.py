"""Published results: one schema, an index that matches the folder, every file cited from the docs and
every command in ``benchmarks/reproduce.sh``; the writer and the publishing step on a scratch folder."""

import glob
import json
import os

import pytest

from winjax.bench import provenance

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benchmarks", "results")
INDEX = provenance.read_index(RESULTS)


def _docs_text() -> str:
    pages = [
        os.path.join(ROOT, "README.md"),
        *glob.glob(os.path.join(ROOT, "docs", "**", "*.md"), recursive=True),
    ]
    return "\n".join(open(p).read() for p in pages)


def test_the_index_lists_exactly_the_files_in_the_folder():
    listed = {e["file"] for e in INDEX} | {p for e in INDEX for p in e.get("plots", [])}
    present = set(os.listdir(RESULTS)) - {provenance.INDEX_FILE}
    assert present - listed == set(), "files in benchmarks/results that the index does not list"
    assert listed - present == set(), "index entries whose files are missing"
    assert all(e["file"] == f"{e['id']}.json" for e in INDEX)


@pytest.mark.parametrize("entry", INDEX, ids=[e["id"] for e in INDEX])
def test_each_result_has_the_schema_and_agrees_with_its_index_entry(entry):
    path = os.path.join(RESULTS, entry["file"])
    with open(path) as f:
        result = json.load(f)
    provenance.check(result, path)
    assert list(result)[: len(provenance.PROVENANCE_KEYS)] == list(provenance.PROVENANCE_KEYS)
    for key in ("benchmark", "command", "device", "commit", "date"):
        assert result[key] == entry[key], f"{entry['id']}: {key} differs between the file and the index"


def test_every_published_file_is_cited_from_the_docs():
    text = _docs_text()
    files = [e["file"] for e in INDEX] + [p for e in INDEX for p in e.get("plots", [])]
    uncited = [f for f in files if f"results/{f}" not in text]
    assert not uncited, f"published but cited nowhere in README.md or docs/: {uncited}"


def test_every_published_command_is_in_reproduce_sh():
    with open(os.path.join(ROOT, "benchmarks", "reproduce.sh")) as f:
        script = f.read()
    missing = [e["id"] for e in INDEX if e["command"] not in script]
    assert not missing, f"benchmarks/reproduce.sh lacks the commands of {missing}"


def _result(tmp_path, name="convergence_cpu.json", **extra):
    result = {**provenance.stamp("convergence", device="CPU (test)"), "rows": [1.0, float("nan")], **extra}
    return provenance.write_result(str(tmp_path / "runs" / name), result)


def test_write_result_puts_provenance_first_and_writes_nan_as_null(tmp_path):
    path = _result(tmp_path)
    with open(path) as f:
        saved = json.load(f)
    assert list(saved)[:7] == list(provenance.PROVENANCE_KEYS) and saved["rows"] == [1.0, None]
    assert saved["date"].endswith("+00:00") and saved["versions"]["python"]


def test_result_text_gives_float32_curves_back_exactly_and_keeps_float64_digits():
    import numpy as np

    curve = np.float32([0.1, 0.8833569, -1.0118, 3e-8, 12345.678]).astype(float).tolist()
    x = {
        "curve": curve,
        "wall_s": np.float64(341.994605288),
        "third": 1 / 3,
        "n": [1, 2],
        "rows": [{"a": 1.5}],
    }
    text = provenance.dumps(x)
    back = json.loads(text)
    assert np.array_equal(np.float32(back["curve"]), np.float32(curve))  # the same float32 values
    assert '"curve": [0.1, 0.8833569, -1.0118, 3e-08, 12345.678]' in text  # their shortest digits
    assert back["wall_s"] == 341.994605288 and back["third"] == 1 / 3  # float64 keeps every digit
    assert back["n"] == [1, 2] and back["rows"] == [{"a": 1.5}]
    with pytest.raises(ValueError, match="not valid JSON"):
        provenance.dumps({"x": [float("nan")]})


def test_write_result_refuses_a_result_without_provenance_and_writes_nothing(tmp_path):
    path = tmp_path / "bad.json"
    with pytest.raises(ValueError, match="no 'commit' key"):
        provenance.write_result(str(path), {"schema": provenance.SCHEMA, "benchmark": "x"})
    assert os.listdir(tmp_path) == []
    with pytest.raises(ValueError, match="not in UTC"):
        bad = {**provenance.stamp("x", device="d"), "date": "2026-01-01T00:00:00+02:00"}
        provenance.write_result(str(path), bad)


def test_command_names_scripts_modules_and_console_scripts():
    assert provenance.command(["/usr/bin/python3", "benchmarks/x.py", "--a", "b c"]) == (
        "python benchmarks/x.py --a 'b c'"
    )
    assert provenance.command(["python", "-m", "winjax", "train"]) == "python -m winjax train"
    assert provenance.command(["python3.12", "-c", "print(1)"]) == "python -c 'print(1)'"
    assert provenance.command(["/venv/bin/python", "/venv/bin/winjax", "bench"]) == "winjax bench"


def test_publish_copies_the_result_and_its_plots_and_updates_the_index(tmp_path):
    src = _result(tmp_path)
    (tmp_path / "runs" / "convergence_cpu_curves.png").write_bytes(b"png")
    folder = str(tmp_path / "results")
    entry = provenance.publish(src, "cpu_shaped", folder=folder)
    assert entry["plots"] == ["cpu_shaped_curves.png"] and entry["device"] == "CPU (test)"
    assert sorted(os.listdir(folder)) == ["cpu_shaped.json", "cpu_shaped_curves.png", "index.json"]
    assert [e["id"] for e in provenance.read_index(folder)] == ["cpu_shaped"]
    with pytest.raises(ValueError, match="already published"):
        provenance.publish(src, "cpu_shaped", folder=folder)
    with pytest.raises(ValueError, match="lower-case words"):
        provenance.publish(src, "cpu-2026-12-14", folder=folder)
    os.remove(tmp_path / "runs" / "convergence_cpu_curves.png")
    provenance.publish(src, "cpu_shaped", folder=folder, replace=True)  # its old plot goes with it
    assert sorted(os.listdir(folder)) == ["cpu_shaped.json", "index.json"]
