"""Bad input and interruptions on the command line: one line ``lfd-drake COMMAND:
error: ...`` naming the culprit and exit status 2 for every expected failure;
130 / 143 and what was kept for Ctrl-C / SIGTERM; property-based tests of the
parsers (scenario YAML, command-line arguments)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lfd_drake.cli import build_parser, main
from lfd_drake.resources import diagrams_dir, scenario_file
from lfd_drake.sim.replay import TrajectoryLog
from lfd_drake.sim.scenario import DumpScenario, LoadScenario, Scenario, ScenarioError

BOX1 = scenario_file("box1")
BOX1_TEXT = BOX1.read_text()

#: Deterministic, modest property-based runs.
PROPERTY = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _run(argv: list[str], capsys) -> tuple[int, str]:
    """``main(argv)`` in this process: its exit status and stderr."""
    handler = signal.getsignal(signal.SIGTERM)
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse
        rc = e.code
    finally:
        signal.signal(signal.SIGTERM, handler)  # main installs its own
    return rc, capsys.readouterr().err


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """Bad files of every kind the cases below pass."""
    d = tmp_path_factory.mktemp("bad")
    (d / "syntax.yaml").write_text("random_seed: 1\nobjects: [\n")
    (d / "type.yaml").write_text('random_seed: "three"\n')
    (d / "missing.scenario.yaml").write_text(
        BOX1_TEXT.replace("lfd_drake/box1.dmd.yaml", "lfd_drake/box7.dmd.yaml")
    )
    (d / "joint.scenario.yaml").write_text(
        BOX1_TEXT.replace("outcome_joint: lid_hinge", "outcome_joint: lid_hinge9")
    )
    (d / "spec.yaml").write_text("sets:\n  - {object: box1\n")
    t = np.linspace(0.0, 1.0, 5)
    q = np.zeros((5, 3))
    TrajectoryLog(t, q, "", {}).save(d / "ok.npz")
    TrajectoryLog(t[::-1].copy(), q, "", {}).save(d / "backwards.npz")
    q_nan = q.copy()
    q_nan[2, 1] = np.nan
    TrajectoryLog(t, q_nan, "", {}).save(d / "nan.npz")
    (d / "text.npz").write_text("not an archive\n")
    (d / "existing.html").write_text("<html></html>")
    (d / "dir").mkdir()
    (d / "pretrain").mkdir()
    (d / "pretrain" / "corpus.npz").write_bytes(b"PK\x03\x04 truncated")
    return d


#: (argv with {d} for the files' directory, what the one line must name).
CASES = {
    # Item 4: YAML syntax errors name the file and the line.
    "scenario-yaml-syntax": (
        ["render", "--scenario", "{d}/syntax.yaml", "--out", "{d}/o.png"],
        ["syntax.yaml", "line 3, column 1"],
    ),
    "data-yaml-syntax": (
        ["render", "--data", "random_seed: [1", "--out", "{d}/o.png"],
        ["<data>", "line 1, column 16"],
    ),
    "spec-yaml-syntax": (
        ["dataset", "build", "{d}/spec.yaml", "--out", "{d}/out"],
        ["spec.yaml", "line 3, column 1"],
    ),
    # Item 5.
    "scenario-dir": (
        ["render", "--scenario", "{d}/dir", "--out", "{d}/o.png"],
        ["dir", "is a directory"],
    ),
    "directive-missing-file": (
        ["render", "--scenario", "{d}/missing.scenario.yaml", "--out", "{d}/o.png"],
        ["missing.scenario.yaml", "directives", "box7.dmd.yaml"],
    ),
    "outcome-joint-missing": (
        ["render", "--scenario", "{d}/joint.scenario.yaml", "--out", "{d}/o.png"],
        ["joint.scenario.yaml", "outcome_joint", "lid_hinge9"],
    ),
    "render-out-dir": (["render", "--out", "{d}/dir"], ["dir", "is a directory"]),
    "pretrain-corpus-truncated": (
        ["pretrain-pcae", "--out", "{d}/pretrain", "--epochs", "1"],
        ["corpus.npz", "damaged"],
    ),
    "bench-seconds-0": (["bench", "station", "--seconds", "0"], ["--seconds"]),
    "bench-seconds-neg": (["bench", "station", "--seconds", "-1"], ["--seconds"]),
    "bench-seconds-nan": (["bench", "station", "--seconds", "nan"], ["--seconds"]),
    # Item 6.
    "opening-unknown": (
        ["render", "--opening", "box9=1.0", "--out", "{d}/o.png"],
        ["box9", "objects: box1"],
    ),
    "opening-limits": (
        ["render", "--opening", "box1=50", "--out", "{d}/o.png"],
        ["box1", "limits [0, 2] rad"],
    ),
    "record-positives": (
        ["record", "--positives", "-1", "--out", "{d}/out"],
        ["--positives"],
    ),
    "replay-backwards": (["replay", "{d}/backwards.npz"], ["backwards.npz", "times"]),
    "replay-list-missing": (
        ["replay", "--list", "{d}/nonexistent"],
        ["nonexistent", "no such directory"],
    ),
    # Item 8.
    "record-mode-both": (
        ["record", "--mode", "both", "--out", "{d}/out"],
        ["--mode", "both"],
    ),
    "scenario-wrong-type": (
        ["render", "--scenario", "{d}/type.yaml", "--out", "{d}/o.png"],
        ["type.yaml", "random_seed"],
    ),
    "npz-not-an-archive": (["replay", "{d}/text.npz"], ["text.npz", "not an npz"]),
    "replay-html-existing": (
        ["replay", "{d}/ok.npz", "--html", "{d}/existing.html", "--wait", "0"],
        ["existing.html", "--overwrite"],
    ),
    "replay-nan": (["replay", "{d}/nan.npz"], ["nan.npz", "non-finite"]),
    # Numeric flags.
    "record-rate-0": (["record", "--rate", "0", "--out", "{d}/out"], ["--rate"]),
    "workers-0": (
        ["record", "--workers", "0", "--out", "{d}/out"],
        ["--workers", ">= 1"],
    ),
    "monitoring-seeds-inf": (
        ["experiment", "monitoring", "--data", "x", "--out", "y", "--seeds", "inf"],
        ["--seeds"],
    ),
    "transfer-alpha": (
        ["experiment", "transfer", "--data", "x", "--out", "y", "--alpha", "2"],
        ["--alpha", "<= 1"],
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_input_is_one_line_naming_it(case, files, capsys):
    argv, names = CASES[case]
    rc, err = _run([a.format(d=files) for a in argv], capsys)
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("lfd-drake ") and ": error: " in lines[0]
    for name in names:
        assert name in lines[0], (name, lines[0])
    assert not (files / "out").exists()  # a rejected run leaves nothing


@pytest.mark.skipif(os.geteuid() != 0, reason="needs /sys (not writable by root)")
def test_an_unwritable_out_names_the_directory(capsys, tmp_path):
    rc, err = _run(["render", "--out", "/sys/lfd_drake_test/o.png"], capsys)
    assert rc == 2 and err.count("\n") == 1
    assert "/sys/lfd_drake_test" in err and "not permitted" in err


def test_debug_prints_the_traceback(files, capsys, monkeypatch):
    argv = ["replay", f"{files}/text.npz"]
    rc, err = _run(["--debug", *argv], capsys)
    assert rc == 2 and "Traceback" in err and err.strip().endswith("NumPy's .npz)")
    monkeypatch.setenv("LFD_DRAKE_DEBUG", "1")
    rc, err = _run(argv, capsys)
    assert rc == 2 and "Traceback" in err


def test_the_help_offers_only_modes_that_are_accepted():
    help_text = build_parser()._subparsers._group_actions[0].choices["record"]
    assert "both" not in help_text.format_help()


# ------------------------------------------------------------------ interruptions

RECORD = [
    "record",
    "--object",
    "box1",
    "--skill",
    "open",
    "--mode",
    "keyframe",
    "--positives",
    "4",
    "--near-misses",
    "0",
]


def _interruptible() -> None:
    # As in a terminal: a test run started in the background (`cmd &` without job
    # control) has SIGINT ignored, which its children inherit, and Python keeps an
    # ignored SIGINT ignored, so Ctrl-C would never reach the command under test.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _record(out: Path, *extra: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "lfd_drake.cli", *RECORD, "--out", str(out), *extra],
        preexec_fn=_interruptible,
        **kw,
    )


def _demos(out: Path) -> int:
    from lfd_drake.data.summary import summarize

    return sum(r.n_positive + r.n_near_miss for r in summarize(out, errors=[]))


@pytest.mark.parametrize(
    ("backend", "sig"),
    [
        ("serial", signal.SIGTERM),
        ("local", signal.SIGTERM),
        ("serial", signal.SIGINT),
    ],
)
def test_a_signal_stops_record_keeps_the_demos_and_a_rerun_resumes(
    tmp_path, backend, sig
):
    out = tmp_path / "d"
    err_file = tmp_path / "stderr"
    extra = ["--backend", backend, "--workers", "2" if backend == "local" else "1"]
    with open(err_file, "wb") as err:
        started = time.monotonic()
        proc = _record(out, *extra, stdout=subprocess.DEVNULL, stderr=err)
        try:
            deadline = time.monotonic() + 300
            # The progress bar shows the first demo done.
            while b" 1/4 " not in err_file.read_bytes().replace(b"\r", b"\n"):
                assert proc.poll() is None, err_file.read_text()
                assert time.monotonic() < deadline
                time.sleep(0.1)
            proc.send_signal(sig)
            t0 = time.monotonic()
            first_demo = t0 - started
            rc = proc.wait(timeout=60)
            # Prompt: it does not finish the demos in flight. The bound scales
            # with the machine's load as the first demo's time does (5 s idle;
            # 14 s was measured with four other processes on 2 cores).
            assert time.monotonic() - t0 < max(5.0, 0.5 * first_demo)
        finally:
            proc.kill()
            proc.wait()
    text = err_file.read_text()
    assert rc == 128 + sig, text
    assert "Traceback" not in text
    # The last line of lfd-drake's own (a killed pool's resource tracker may warn
    # after it, in the same stderr).
    last = [
        line
        for line in text.replace("\r", "\n").strip().splitlines()
        if line.startswith("lfd-drake")
    ][-1]
    kept = _demos(out)
    assert 1 <= kept < 4
    word = "terminated" if sig == signal.SIGTERM else "interrupted"
    assert last == (
        f"lfd-drake record: {word}: {kept} demos kept in {out}; re-run the same "
        "command to resume"
    )
    # The re-run records the rest only.
    proc = subprocess.run(
        [sys.executable, "-m", "lfd_drake.cli", *RECORD, "--out", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert f'"skipped": {kept}' in proc.stdout
    assert f'"recorded": {4 - kept}' in proc.stdout
    assert _demos(out) == 4


# ------------------------------------------------------------ property-based


def _mutate(text: str, data: st.DataObject) -> str:
    """``text`` with a few random edits: characters deleted, inserted, replaced."""
    chars = list(text)
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(chars)))
        op = data.draw(st.sampled_from(["delete", "insert", "replace"]))
        new = data.draw(st.sampled_from(list(":[]{}-,'\"#!&*\n\t x0.9e")))
        if op == "delete" and i < len(chars):
            del chars[i]
        elif op == "insert":
            chars.insert(i, new)
        elif i < len(chars):
            chars[i] = new
    return "".join(chars)


@PROPERTY
@given(data=st.data())
def test_mutated_scenario_yaml_loads_or_is_a_scenario_error(data):
    text = _mutate(BOX1_TEXT, data)
    try:
        scenario = LoadScenario(data=text)
    except ScenarioError as e:
        assert str(e).startswith("<data>")
    else:
        assert isinstance(scenario, Scenario)


@PROPERTY
@given(data=st.data())
def test_a_mutated_scenario_file_is_an_error_naming_it(data, tmp_path):
    path = tmp_path / "mutated.scenario.yaml"
    path.write_text(_mutate(BOX1_TEXT, data))
    try:
        LoadScenario(filename=path)
    except ScenarioError as e:
        assert str(e).startswith(str(path))


_FIELDS = ["random_seed", "robot", "objects", "cameras", "depth_noise", "controller"]
_SUBFIELDS = ["name", "tcp_offset", "home_q", "width", "fps", "dropout", "kp_arm"]
_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-10, 10)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=5),
    lambda inner: (
        st.lists(inner, max_size=3)
        | st.dictionaries(st.sampled_from(_SUBFIELDS), inner, max_size=3)
    ),
    max_leaves=6,
)


@PROPERTY
@given(doc=st.dictionaries(st.sampled_from(_FIELDS), _VALUES, max_size=3))
def test_random_scenario_values_load_or_name_the_field(doc):
    text = yaml.safe_dump(doc)
    try:
        LoadScenario(data=text)
    except ScenarioError as e:
        assert str(e).startswith("<data>")


def _flags(command: list[str]) -> list[str]:
    """The option strings of the parser of ``command``."""
    parser = build_parser()
    for name in command:
        sub = next(
            a for a in parser._actions if a.dest in ("command", "dataset_command")
        )
        parser = sub.choices[name]
    return [s for a in parser._actions for s in a.option_strings]


_COMMANDS = [["record"], ["render"], ["bench"], ["replay"], ["dataset", "build"]]
_WORDS = ["0", "-1", "1", "2.5", "nan", "inf", "box1", "both", "x=1", "", "--", "-"]


@PROPERTY
@given(data=st.data())
def test_random_arguments_parse_or_exit_0_or_2(data, capsys):
    command = data.draw(st.sampled_from(_COMMANDS))
    tokens = st.sampled_from(_flags(command) + _WORDS) | st.text(max_size=4)
    argv = command + data.draw(st.lists(tokens, max_size=6))
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:
        assert e.code in (0, 2), argv
    else:
        assert args.handler
    capsys.readouterr()


def test_the_packaged_scenarios_still_load_as_files_and_as_data():
    for path in sorted(diagrams_dir().glob("*.scenario.yaml")):
        text = DumpScenario(LoadScenario(filename=path))
        if "base:" not in path.read_text():
            assert DumpScenario(LoadScenario(data=path.read_text())) == text
        assert DumpScenario(LoadScenario(data=text)) == text
    empty = {DumpScenario(LoadScenario(data=d)) for d in ("", "# nothing")}
    assert empty == {DumpScenario(Scenario())}


def test_an_unwritable_directory_is_named_not_the_temporary_file(tmp_path, monkeypatch):
    # As root every directory is writable: mkstemp's error as a user sees it.
    from lfd_drake import fileio

    def denied(dir, prefix, suffix):
        raise PermissionError(13, "Permission denied", f"{dir}/{prefix}x{suffix}")

    monkeypatch.setattr(fileio.tempfile, "mkstemp", denied)
    with pytest.raises(PermissionError) as info:
        fileio.atomic_write_bytes(tmp_path / "o.png", b"x")
    assert info.value.filename == str(tmp_path / "o.png")


def test_sigterm_of_a_local_monitoring_run_exits_and_a_rerun_completes(tmp_path):
    # Jobs still queued in the loky pool when the signal comes: the run must exit
    # 143 at once (a stop used to cancel their futures under loky's shutdown, which
    # killed its manager thread and hung the interpreter's exit).
    data = tmp_path / "demos"
    rec = subprocess.run(
        [sys.executable, "-m", "lfd_drake.cli", "record", "--object", "box1"]
        + ["--skill", "open", "--mode", "keyframe", "--positives", "6"]
        + ["--near-misses", "2", "--seed", "5", "--out", str(data)],
        capture_output=True,
        text=True,
    )
    assert rec.returncode == 0, rec.stderr
    out = tmp_path / "mon"
    argv = [sys.executable, "-m", "lfd_drake.cli", "experiment", "monitoring"]
    argv += ["--data", str(data), "--methods", "pca", "--seeds", "8", "--quiet"]
    argv += ["--no-plots", "--backend", "local", "--workers", "2", "--out", str(out)]
    results = out / "results.jsonl"
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 300
        while not (results.exists() and results.read_text().strip()):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert rc == 143
    kept = len(results.read_text().splitlines())
    assert 1 <= kept < 8
    again = subprocess.run(argv + ["--json"], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert len(results.read_text().splitlines()) == 8
