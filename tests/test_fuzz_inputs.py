"""Malformed TOML, JSON, YAML and images thrown at every CLI: exit code 2, one line on stderr
naming the file, no traceback, nothing changed in the output folder."""
from __future__ import annotations

import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.test_inputs import FLEET, GOOD, _free_map, _paths_doc

TASK = ('[[uav]]\nname = "a"\nstart = [1.0, 1.0]\ngoal = [2.0, 2.0]\n'
        '[[uav]]\nname = "b"\nstart = [3.0, 1.0]\ngoal = [4.0, 2.0]\n')
MAP_YAML = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
BAD_VALUES = ['[true, 1.0]', '"x"', '[1.0]', '[nan, 1.0]', '{}', '[[1.0, 2.0]]', 'true', '1e400', '""', '-5', '1e308',
              '"../x"', '"/abs/x"']
FUZZ = settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)

junk = st.binary(max_size=40).map(lambda b: b"\x00[" + b)  # never valid TOML, JSON or YAML
identifier = st.from_regex(r"zz[a-z_]{0,8}", fullmatch=True)


def toml_mutation(text: str):
    """A TOML text made wrong in one place: junk, an unknown key, or a wrong value."""
    keys = [line.split(" = ")[0] for line in text.splitlines() if " = " in line]
    unknown = st.tuples(identifier, st.sampled_from(["1", '"x"', "true"])).map(
        lambda kv: f"{kv[0]} = {kv[1]}\n{text}".encode())

    def replace(kv):
        key, value = kv
        lines = text.splitlines()
        k = next(i for i, line in enumerate(lines) if line.startswith(key + " = "))
        lines[k] = f"{key} = {value}"
        return ("\n".join(lines) + "\n").encode()

    strings = {line.split(" = ")[0] for line in text.splitlines() if " = " in line and line.split(" = ")[1].startswith('"')}
    # another string where a string belongs can be perfectly valid ("x" for a name): not a mutation
    wrong = st.tuples(st.sampled_from(keys), st.sampled_from(BAD_VALUES)).filter(
        lambda kv: not (kv[0] in strings and kv[1] == '"x"')).map(replace)
    truncated = st.integers(1, len(text) - 1).map(lambda n: text[:n].encode() + b"\n[[[")
    return st.one_of(junk, unknown, wrong, truncated)


def _json_mutation(doc: dict):
    def wrong(kv):
        key, value = kv
        d = json.loads(json.dumps(doc))
        d["paths"][0][key] = value
        return json.dumps(d).encode()

    bad = st.one_of(st.booleans(), st.text(max_size=3), st.lists(st.booleans(), max_size=3),
                    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))
    return st.one_of(junk, st.tuples(st.sampled_from(["name", "t_s", "xy_m"]), bad).map(wrong),
                     st.binary(min_size=1, max_size=30).map(lambda b: json.dumps(doc).encode()[:-2] + b"\x00" + b))


yaml_mutation = st.one_of(junk, st.sampled_from([
    "image: m.pgm\nresolution: [\n", "image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n",
    "image: 5\nresolution: 0.05\norigin: [0, 0, 0]\n", "- a\n- b\n", "image: m.pgm\nresolution: 0.05\norigin: x\n",
    "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: [1]\n", "image: missing.pgm\nresolution: 0.05\norigin: [0, 0]\n",
    "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: .nan\n"]).map(str.encode))
image_mutation = st.one_of(
    junk,
    st.tuples(st.integers(3, 100000), st.integers(3, 100000), st.binary(max_size=8)).map(
        lambda whb: f"P5\n{whb[0]} {whb[1]}\n255\n".encode() + whb[2]),  # truncated or absurd
    st.binary(max_size=30).map(lambda b: b"\x89PNG\r\n\x1a\n" + b))


def _folder(tmp: Path) -> Path:
    _free_map(tmp)
    (tmp / "t.toml").write_text(TASK)
    (tmp / "f.toml").write_text(FLEET)
    (tmp / "s.json").write_text(json.dumps(_paths_doc(GOOD)))
    out = tmp / "out"
    out.mkdir()
    (out / "a.plan").write_text("old plan a\n")
    (out / "s.json").write_text("old solution\n")
    return out


def _run(main, argv, folder: Path, broken: str) -> None:
    out = folder / "out"
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    text = err.getvalue()
    assert code == 2, (broken, text)
    assert len(text.strip().splitlines()) == 1 and "Traceback" not in text, text
    assert broken in text, (broken, text)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _case(main, argv_of, name: str, data: bytes) -> None:
    tmp = Path(tempfile.mkdtemp())
    try:
        _folder(tmp)
        (tmp / name).write_bytes(data)
        _run(main, argv_of(tmp), tmp, name)
    finally:
        shutil.rmtree(tmp)


def _plan_argv(tmp: Path):
    return ["plan", "--map", str(tmp / "m.yaml"), "--task", str(tmp / "t.toml"), "--out", str(tmp / "out" / "s.json")]


def _convert_argv(tmp: Path):
    return ["convert", str(tmp / "s.json"), "--frame", str(tmp / "f.toml"), "--out", str(tmp / "out")]


def _export_argv(tmp: Path):
    return ["export", "--fleet", str(tmp / "f.toml"), "--out", str(tmp / "out")]


@FUZZ
@given(st.one_of(toml_mutation(TASK).map(lambda d: ("t.toml", d)), yaml_mutation.map(lambda d: ("m.yaml", d)),
                 image_mutation.map(lambda d: ("m.pgm", d))))
def test_fuzz_planner_plan(case):
    from planner.cli import main

    _case(main, _plan_argv, *case)


@FUZZ
@given(st.one_of(_json_mutation(_paths_doc(GOOD)).map(lambda d: ("s.json", d)),
                 toml_mutation(FLEET).map(lambda d: ("f.toml", d)), yaml_mutation.map(lambda d: ("m.yaml", d)),
                 image_mutation.map(lambda d: ("m.pgm", d))))
def test_fuzz_mission_io_convert(case):
    from mission_io.__main__ import main

    _case(main, _convert_argv, *case)


@FUZZ
@given(st.one_of(toml_mutation(FLEET).map(lambda d: ("f.toml", d)), yaml_mutation.map(lambda d: ("m.yaml", d)),
                 image_mutation.map(lambda d: ("m.pgm", d))))
def test_fuzz_gcs_export(case):
    from gcs.cli import main

    _case(main, _export_argv, *case)
