"""The `flexarm simulate` command: output formats, exit statuses, and validation of every
configuration field at the boundary; hostile inputs and outputs and Ctrl-C in a real process."""

import contextlib
import csv
import dataclasses
import json
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_flexarm
from processes import cpu_ticks, descendants, running
from serving import serve_flexarm
from viser_client import ViserTab
from waiting import wait_until

import flexarm_core as fc
from app import cli, files
from app.sweeping import STOPPING
from flexarm_core.config import PRESETS, dict_to_toml, one_line

JSON_KEYS = {"tf_s", "link1_frequencies_hz", "link2_frequencies_hz", "reference_final_deg",
             "final_deg", "peak_torque_nm", "max_tracking_error_deg", "max_tip_deflection_m",
             "residual_tip_deflection_m", "max_liapunov", "final_liapunov"}


def run(args: list[str], capsys) -> tuple[int, str, str]:
    try:
        cli.main(args)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


def paper_dict() -> dict:
    return tomllib.loads(PRESETS.joinpath("paper.toml").read_text())


def write_config(tmp_path, data: dict):
    path = tmp_path / "config.toml"
    path.write_text(dict_to_toml(data))
    return path


def test_json_metrics_of_the_paper_preset(capsys):
    code, out, _ = run(["simulate", "--preset", "paper", "--json"], capsys)
    assert code == 0
    metrics = json.loads(out)
    assert set(metrics) >= JSON_KEYS
    assert 0.5 < metrics["tf_s"] < 3.0
    np.testing.assert_allclose(metrics["final_deg"], [45.0, 30.0], atol=0.01)
    np.testing.assert_allclose(metrics["reference_final_deg"], [45.0, 30.0], atol=0.01)
    assert metrics["final_liapunov"] < 1e-3 * metrics["max_liapunov"]


def test_csv_time_series_at_one_kilohertz(tmp_path, capsys):
    path = tmp_path / "run.csv"
    code, _, _ = run(["simulate", "--preset", "paper", "--csv", str(path)], capsys)
    assert code == 0
    header = path.read_text().splitlines()[0]
    assert header == files.CSV_COLUMNS
    data = np.loadtxt(path, delimiter=",", skiprows=2)
    assert data.shape[1] == 16
    np.testing.assert_allclose(np.diff(data[:, 0]), 1e-3, atol=1e-9)
    reference = fc.simulate(fc.load_preset("paper"))
    column = header.split(",")
    np.testing.assert_allclose(data[:, column.index("theta2")], reference.theta[:, 1],
                               rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(data[:, column.index("liapunov")], reference.liapunov,
                               rtol=1e-8, atol=1e-14)


def test_edited_copy_of_a_preset_runs_with_config(tmp_path, capsys):
    data = paper_dict()
    data["maneuver"]["delta"] = 0.2
    code, out, _ = run(["simulate", "--config", str(write_config(tmp_path, data)), "--json"],
                       capsys)
    assert code == 0
    slower = json.loads(out)["tf_s"]
    _, out, _ = run(["simulate", "--preset", "paper", "--json"], capsys)
    assert slower > json.loads(out)["tf_s"]  # more smoothing, longer maneuver


def out_of_range_values(config: fc.Config):
    """(dotted field, bad value) for every numeric field, just outside its allowed range."""
    for path, f, value in walk(config, ""):
        meta = f.metadata
        if "choices" in meta:
            yield path, "no-such-kind"
        elif "int_range" in meta:
            yield path, [meta["int_range"][1] + 1, 2]
        elif "int" in meta:
            yield path, meta["int"][1] + 1
            yield path, meta["int"][0] - 1
        elif "range" in meta:
            lo, hi, _, _ = meta["range"]
            bad = hi * 1.5 + 1 if math.isfinite(hi) else -1.0
            yield path, [bad, value[1]] if meta.get("pair") else bad
            yield path, [lo - 1.0, value[1]] if meta.get("pair") else lo - 1.0


def walk(obj, prefix):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from walk(value, f"{prefix}{f.name}.")
        elif f.metadata:
            yield f"{prefix}{f.name}", f, value


CASES = list(out_of_range_values(fc.load_preset("paper")))


def test_every_field_has_a_range():
    def leaves(obj, prefix):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                yield from leaves(value, f"{prefix}{f.name}.")
            else:
                yield f"{prefix}{f.name}"

    numeric = set(leaves(fc.load_preset("paper"), "")) - {"name", "description"}
    assert len(numeric) == 43
    assert {path for path, _ in CASES} == numeric


@pytest.mark.parametrize(("field", "bad"), CASES, ids=[f"{p}={b}" for p, b in CASES])
def test_out_of_range_field_exits_2_naming_field_and_range(field, bad, tmp_path, capsys):
    data = paper_dict()
    *tables, key = field.split(".")
    node = data
    for t in tables:
        node = node.setdefault(t, {})
    node[key] = bad
    code, out, err = run(["simulate", "--config", str(write_config(tmp_path, data))], capsys)
    assert code == 2, out + err
    assert field in err
    assert "must be" in err and "got" in err


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda d: d["arm"]["link1"].update(hub_radius=0.6), "arm.link1.hub_radius"),
    (lambda d: d["maneuver"].update(wobble=1), "maneuver.wobble"),
    (lambda d: d["maneuver"].update(delta="fast"), "maneuver.delta"),
    (lambda d: d["maneuver"].update(target_deg=[0.0, 0.0]), "maneuver.target_deg"),
    (lambda d: d["controller"].update(g12=float("nan")), "controller.g12"),
])
def test_other_invalid_inputs_exit_2(edit, needle, tmp_path, capsys):
    data = paper_dict()
    edit(data)
    code, _, err = run(["simulate", "--config", str(write_config(tmp_path, data))], capsys)
    assert code == 2
    assert needle in err


def test_bad_command_lines_exit_2(tmp_path, capsys):
    assert run(["simulate"], capsys)[0] == 2
    assert run(["simulate", "--preset", "paper", "--config", "x.toml"], capsys)[0] == 2
    code, _, err = run(["simulate", "--preset", "nope"], capsys)
    assert code == 2 and "paper" in err  # lists the presets
    code, _, err = run(["simulate", "--config", str(tmp_path / "missing.toml")], capsys)
    assert code == 2 and "missing.toml" in err
    broken = tmp_path / "broken.toml"
    broken.write_text("[maneuver\n")
    assert run(["simulate", "--config", str(broken)], capsys)[0] == 2


def test_unreachable_target_exits_3(tmp_path, capsys):
    data = paper_dict()
    data["maneuver"]["target_deg"] = [90.0, 90.0]
    code, _, err = run(["simulate", "--config", str(write_config(tmp_path, data))], capsys)
    assert code == 3
    assert "90.00, 90.00" in err and "joint" in err


def test_console_script_runs_in_a_fresh_process():
    exe = [sys.executable, "-m", "app.cli", "simulate", "--preset", "de-luca-siciliano-1991",
           "--json"]
    done = subprocess.run(exe, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert set(json.loads(done.stdout)) >= JSON_KEYS


# Hostile inputs and outputs: each must end with status 2 and one line on stderr, never a
# traceback, a hang or an endless read. They run `main()`, what the console script calls, in
# this process (a fresh process costs a second of imports each); Ctrl-C runs a real one.

FLEXARM = str(Path(sys.executable).with_name("flexarm"))
TIMEOUT_S = 60.0  # a safety net only: every command below ends within seconds
IS_ROOT = os.geteuid() == 0  # root reads and writes files whatever their permissions
HUGE = "9" * 400



def refusal(done: subprocess.CompletedProcess) -> str:
    """The one line of stderr of a command that exited with status 2."""
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexarm: "), done.stderr
    return lines[0]


def config_file(tmp_path: Path, content: bytes | str) -> str:
    path = tmp_path / "config.toml"
    if isinstance(content, str):
        path.write_text(content)
    else:
        path.write_bytes(content)
    return str(path)


def fifo(tmp_path: Path) -> str:
    path = tmp_path / "fifo.toml"
    os.mkfifo(path)
    return str(path)


HOSTILE_CONFIGS = {  # name: (the --config argument made in tmp_path, a part of the message)
    "binary": (lambda p: config_file(p, b"\xff\xfe\x00\x01\x80"), "not UTF-8 text"),
    "latin-1": (lambda p: config_file(p, 'name = "café"\n'.encode("latin-1")), "not UTF-8"),
    "arrays 10000 deep": (lambda p: config_file(p, "x = " + "[" * 10_000 + "]" * 10_000),
                          "nested too deeply"),
    "tables 10000 deep": (lambda p: config_file(p, "[" + ".".join(["a"] * 10_000) + "]"),
                          "nested too deeply"),
    "1e400": (lambda p: config_file(p, "[maneuver]\ndelta = 1e400\n"), "maneuver.delta"),
    "400-digit float": (lambda p: config_file(p, f"[maneuver]\ndelta = {HUGE}.0\n"),
                        "maneuver.delta"),
    "400-digit integer for a float": (lambda p: config_file(p, f"[maneuver]\ndelta = {HUGE}\n"),
                                      "maneuver.delta"),
    "400-digit integer in a pair": (
        lambda p: config_file(p, f"[maneuver]\ntarget_deg = [-{HUGE}, 0]\n"),
        "maneuver.target_deg[0]"),
    "400-digit mode count": (lambda p: config_file(p, f"[arm]\nn_modes = [{HUGE}, 2]\n"),
                             "arm.n_modes"),
    "5000-digit integer": (lambda p: config_file(p, "x = " + "9" * 5000), "too many digits"),
    "a string for a number": (lambda p: config_file(p, '[maneuver]\ndelta = "fast"\n'),
                              "maneuver.delta"),
    "a boolean for a number": (lambda p: config_file(p, "[simulation]\nsettle = true\n"),
                               "simulation.settle"),
    "a date for a number": (lambda p: config_file(p, "[simulation]\nsettle = 1979-05-27\n"),
                            "simulation.settle"),
    "a number for a table": (lambda p: config_file(p, "maneuver = 3\n"), "must be a table"),
    "a number for a choice": (lambda p: config_file(p, "[controller]\nkind = 1\n"),
                              "controller.kind"),
    "a huge string for a choice": (
        lambda p: config_file(p, f'[controller]\nkind = "{"x" * 900_000}"\n'), "controller.kind"),
    "a key with a newline": (lambda p: config_file(p, '"a\\nb" = 1\n'), "unknown key"),
    "not TOML": (lambda p: config_file(p, "[maneuver\n"), "not valid TOML"),
    "over 1 MB": (lambda p: config_file(p, "#" * 2_000_000), "larger than"),
    "/dev/zero": (lambda p: "/dev/zero", "not a regular file"),
    "a FIFO": (fifo, "not a regular file"),
    "a directory": (lambda p: str(p), "Is a directory"),
    "a missing file": (lambda p: str(p / "missing.toml"), "No such file or directory"),
    "a name with a newline": (lambda p: str(p / "new\nline.toml"), "No such file"),
}


@pytest.mark.parametrize("case", HOSTILE_CONFIGS)
def test_a_hostile_config_file_exits_2_with_one_line(case: str, tmp_path: Path) -> None:
    make, needle = HOSTILE_CONFIGS[case]
    line = refusal(run_flexarm(["simulate", "--config", make(tmp_path)]))
    assert needle in line


@pytest.mark.parametrize("args", [["--preset", "../paper"], ["--preset", ""],
                                  ["--preset", "paper\n"]], ids=["../paper", "empty", "newline"])
def test_a_bad_preset_name_exits_2_with_one_line(args: list[str]) -> None:
    assert "unknown preset" in refusal(run_flexarm(["simulate", *args]))


@pytest.mark.skipif(IS_ROOT, reason="root reads a file without read permission")
def test_a_config_without_read_permission_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "secret.toml"
    path.write_text("")
    path.chmod(0)
    assert "Permission denied" in refusal(run_flexarm(["simulate", "--config", str(path)]))


def outputs(tmp_path: Path) -> dict[str, tuple[str, str]]:
    """name: (an output path that cannot be written, the reason the message gives)."""
    (tmp_path / "a file").write_text("")
    return {"missing directory": (str(tmp_path / "missing" / "out"), "No such file or directory"),
            "directory": (str(tmp_path), "Is a directory"),
            "full disk": ("/dev/full", "No space left on device"),
            "under a file": (str(tmp_path / "a file" / "out"), "Not a directory")}


@pytest.mark.parametrize("target", ["missing directory", "directory", "full disk",
                                    "under a file"])
@pytest.mark.parametrize(("command", "option"), [("simulate", "--csv"), ("record", "--output")])
def test_an_output_that_cannot_be_written_exits_2_naming_it(command: str, option: str,
                                                            target: str, tmp_path: Path) -> None:
    path, reason = outputs(tmp_path)[target]
    flag = "--csv" if command == "simulate" else "-o"
    line = refusal(run_flexarm([command, "--preset", "paper", flag, path]))
    assert f"{option}: cannot write {path}: {reason}" in line


@pytest.mark.parametrize(("target", "reason"), [("full disk", "is not a directory"),
                                                ("under a file", "Not a directory")])
def test_figures_into_a_non_directory_exit_2(target: str, reason: str, tmp_path: Path) -> None:
    path, _ = outputs(tmp_path)[target]
    line = refusal(run_flexarm(["figures", "--preset", "paper", "-o", path]))
    assert "--output" in line and path in line and reason in line


@pytest.mark.skipif(IS_ROOT, reason="root writes a read-only file")
@pytest.mark.parametrize(("command", "flag", "option"), [("simulate", "--csv", "--csv"),
                                                         ("record", "-o", "--output")])
def test_a_read_only_output_exits_2(command: str, flag: str, option: str,
                                    tmp_path: Path) -> None:
    path = tmp_path / "read-only"
    path.write_text("")
    path.chmod(0o444)
    line = refusal(run_flexarm([command, "--preset", "paper", flag, str(path)]))
    assert f"{option}: cannot write {path}: Permission denied" in line


def read_output(fd: int, process: subprocess.Popen) -> bytes:
    """The next bytes that `process` writes into the FIFO `fd` (opened non-blocking), or b""
    once it has exited and they are all read. A writer that opens and closes the FIFO first
    (np.savetxt does) is waited out."""
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        exited = process.poll() is not None
        select.select([fd], [], [], 0.1)
        try:
            data = os.read(fd, 1 << 16)
        except BlockingIOError:  # a writer, nothing written yet
            data = b""
        if data or exited:
            return data
    return b""


@pytest.mark.parametrize(("command", "flag"), [("simulate", "--csv"), ("record", "-o")])
def test_ctrl_c_ends_a_command_quietly_with_status_130(command: str, flag: str,
                                                       tmp_path: Path) -> None:
    # The command writes its output (megabytes) into a FIFO that this test reads: the first
    # bytes show that it is running, and it then waits on the full pipe until drained.
    long_run = paper_dict()
    long_run["simulation"]["settle"] = 60.0
    output = tmp_path / "output"
    os.mkfifo(output)
    reader = os.open(output, os.O_RDONLY | os.O_NONBLOCK)  # the command's open does not wait
    args = [FLEXARM, command, "--config", str(write_config(tmp_path, long_run)), flag,
            str(output)]
    process = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert read_output(reader, process), "the command wrote nothing"
        process.send_signal(signal.SIGINT)
        while read_output(reader, process):
            pass  # drained until the command has exited
        _, err = process.communicate(timeout=TIMEOUT_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        os.close(reader)
    assert process.returncode == 130, err
    assert err == ""


# flexarm sweep


def test_sweep_writes_a_row_per_run_with_the_paths_status_and_metrics(tmp_path: Path) -> None:
    out = tmp_path / "study"
    done = run_flexarm(["sweep", "--preset", "paper", "--vary", "maneuver.delta=0:0.2:3",
                        "--vary", "maneuver.target_deg[0]=45,60", "--workers", "2",
                        "-o", str(out)])
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    header = list(rows[0])
    assert header[:4] == ["maneuver.delta", "maneuver.target_deg[0]", "status", "message"]
    assert set(header) >= {"tf_s", "peak_torque_nm_1", "peak_torque_nm_2",
                           "max_tip_deflection_m_1", "max_tip_deflection_m_2",
                           "residual_tip_deflection_m_2", "settling_time_s", "max_liapunov"}
    assert [(r["maneuver.delta"], r["maneuver.target_deg[0]"]) for r in rows] == [
        (d, t) for d in ("0.0", "0.1", "0.2") for t in ("45.0", "60.0")]
    paper_row = rows[2]  # the paper's maneuver: delta = 0.1 s to (45, 30) deg
    assert paper_row["status"] == "ok" and float(paper_row["tf_s"]) == pytest.approx(1.2245,
                                                                                    abs=1e-4)
    data = json.loads((out / "sweep.json").read_text())
    assert data["shape"] == [3, 2] and data["vary"]["maneuver.delta"] == [0.0, 0.1, 0.2]
    figure = ET.parse(out / "tradeoffs.svg").getroot()  # four heat maps of the 3 x 2 runs
    cells = figure.findall(".//{http://www.w3.org/2000/svg}g[@class='cells']")
    assert [len(map_cells) for map_cells in cells] == [6] * 4
    assert "6 of 6 runs done, 0 failed" in done.stdout


def test_an_unreachable_target_in_a_sweep_is_a_row_with_its_reason(tmp_path: Path) -> None:
    done = run_flexarm(["sweep", "--preset", "paper", "--vary", "maneuver.target_deg[1]=90",
                        "--vary", "maneuver.target_deg[0]=45,90", "--workers", "1",
                        "-o", str(tmp_path)])
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert [r["status"] for r in rows] == ["ok", "UnreachableTargetError"]
    assert "cannot reach the target [90.00, 90.00] deg" in rows[1]["message"]
    assert rows[1]["tf_s"] == "nan" and float(rows[0]["tf_s"]) > 0


@pytest.mark.parametrize(("vary", "needle"), [
    ("maneuver.delta=0:11:3", "maneuver.delta: must be in [0, 10] s"),
    ("maneuver.nope=1,2", "maneuver.nope: not a configuration field"),
    ("maneuver.delta=a:b:3", "maneuver.delta: 'a' is not a number"),
    ("maneuver.delta=0:1:0", "COUNT must be in [1, 10000]"),
    ("maneuver.delta=__import__('os')", "is not a number"),  # parsed, never evaluated
    ("arm.n_modes=1:3:3", "vary one element of it, e.g. arm.n_modes[0]"),
    ("controller.kind=tracking,fast", "controller.kind: must be one of"),
])
def test_a_bad_sweep_path_or_range_exits_2_naming_it(vary: str, needle: str,
                                                      tmp_path: Path) -> None:
    line = refusal(run_flexarm(["sweep", "--preset", "paper", "--vary", vary,
                                "-o", str(tmp_path)]))
    assert needle in line
    assert not (tmp_path / "sweep.csv").exists()  # refused before any run


TOO_MANY_DIGITS = "9" * 5000  # int() refuses to read more than 4300 digits


@pytest.mark.filterwarnings("error")  # numpy's overflow warnings would be lines on stderr
@pytest.mark.parametrize(("args", "needle"), [
    (["--vary", f"arm.n_modes[0]=1:{HUGE}:3"], "--vary arm.n_modes[0]: must be an integer in "
                                               "[1, 6], got an integer beyond 1e300"),
    (["--vary", f"controller.delay_samples=1:{HUGE}:3"],
     "--vary controller.delay_samples: must be an integer in [0, 100]"),
    (["--vary", f"controller.delay_samples={TOO_MANY_DIGITS}"],
     "is not an integer in [0, 100]"),
    (["--vary", f"controller.sensor_noise.seed=0:{2**64}:3"],
     "--vary controller.sensor_noise.seed: must be an integer in [0, 4294967295]"),
    (["--vary", "controller.sensor_noise.seed=1e30"], "is not an integer in [0, 4294967295]"),
    (["--vary", f"maneuver.delta=0:1:{TOO_MANY_DIGITS}"], "COUNT must be in [1, 10000]"),
    (["--vary", f"maneuver.delta=0:1:{HUGE}"], "COUNT must be in [1, 10000]"),
    (["--vary", "maneuver.delta=-1.7e308:1.7e308:3"],  # STOP - START overflows
     "--vary maneuver.delta: must be in [0, 10] s, got -1.7e+308"),
    (["--vary", f"maneuver.delta=0:{HUGE}:3"],  # beyond a double: quoted as written
     "--vary maneuver.delta: must be in [0, 10] s, got '999"),
    (["--vary", "maneuver.delta=0.1", "--workers", TOO_MANY_DIGITS], "--workers must be in "
                                                                     "[1, 1024]"),
    (["--vary", "maneuver.delta=0.1", "--workers", HUGE], "--workers must be in [1, 1024]"),
    (["--vary", "maneuver.delta=0.1", "--workers", "two"], "--workers must be in [1, 1024]"),
], ids=["400-digit mode count", "400-digit delay", "5000-digit delay", "seed beyond 64 bits",
        "1e30 seed", "5000-digit COUNT", "400-digit COUNT", "overflowing range",
        "400-digit delta", "5000-digit workers", "400-digit workers", "workers in words"])
def test_a_huge_number_in_a_sweep_exits_2_naming_the_option_and_range(args: list[str],
                                                                     needle: str,
                                                                     tmp_path: Path) -> None:
    line = refusal(run_flexarm(["sweep", "--preset", "paper", *args, "-o", str(tmp_path)]))
    assert needle in line
    assert len(line) < 200  # the value is quoted cut short
    assert not (tmp_path / "sweep.csv").exists()  # refused before any run


def test_a_scheduler_that_never_answers_exits_2_in_one_line(tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    # A listening socket that is never read: the kernel accepts each connection (the TCP
    # handshake completes) and nothing ever answers.
    with socket.create_server(("127.0.0.1", 0)) as silent:
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        done = subprocess.run([FLEXARM, "sweep", "--preset", "paper", "--vary",
                               "maneuver.delta=0.1", "--scheduler", address,
                               "-o", str(tmp_path)],
                              capture_output=True, text=True, timeout=TIMEOUT_S)
    line = refusal(done)
    assert f"--scheduler {address}: no Dask scheduler answered there within 10 s" in line
    assert not (tmp_path / "sweep.csv").exists()


@pytest.mark.parametrize("presses", [1, 3], ids=["once", "three times"])
def test_ctrl_c_stops_a_sweep_and_writes_what_finished(presses: int, tmp_path: Path) -> None:
    """The first Ctrl-C promises to write what finished; pressed again while the runs under
    way finish, Ctrl-C keeps that promise (the summary, the files and status 130)."""
    stdout, stderr = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    with stdout.open("w") as out, stderr.open("w") as err:  # files: no pipe a worker holds open
        process = subprocess.Popen(
            [FLEXARM, "sweep", "--preset", "paper", "--vary", "maneuver.delta=0:0.3:2000",
             "--workers", "2", "-o", str(tmp_path)], stdin=subprocess.DEVNULL,
            stdout=out, stderr=err, text=True,
            start_new_session=True)  # a process group of its own, as a terminal's foreground job
    try:
        # 6 s of CPU time of the workers and the server they are forked from: past their
        # start (about 1 s), runs are under way.
        wait_until(lambda: process.poll() is not None
                   or sum(cpu_ticks(pid) for pid in descendants(process.pid)) >= 600,
                   "6 s of the workers' CPU time", TIMEOUT_S)
        assert process.poll() is None
        workers = descendants(process.pid)
        os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches the workers too
        wait_until(lambda: process.poll() is not None or STOPPING in stderr.read_text(),
                   "the promise to write what finished", TIMEOUT_S)
        for _ in range(presses - 1):
            os.killpg(process.pid, signal.SIGINT)
        process.wait(timeout=TIMEOUT_S)
        wait_until(lambda: not any(running(pid) for pid in workers), "the workers to exit",
                   TIMEOUT_S)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the command and any worker it left
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    out, err = stdout.read_text(), stderr.read_text()
    assert process.returncode == 130 and "Traceback" not in err, err
    assert err.splitlines() == [STOPPING]
    status = [row["status"] for row in csv.DictReader((tmp_path / "sweep.csv").open())]
    assert len(status) == 2000 and status.count("ok") > 0 and status.count("not run") > 0
    assert len(json.loads((tmp_path / "sweep.json").read_text())["columns"]["status"]) == 2000
    assert "not run (stopped)" in out


# A settings file a tab uploads is read as --config reads a file, and `serve --config`.

@pytest.mark.parametrize("case", HOSTILE_CONFIGS)
def test_an_uploaded_file_is_refused_with_the_message_of_simulate_config(case: str,
                                                                         tmp_path: Path) -> None:
    make, _ = HOSTILE_CONFIGS[case]
    path = Path(make(tmp_path))
    if not path.is_file():
        pytest.skip("not a file's content: nothing a tab can upload")
    line = refusal(run_flexarm(["simulate", "--config", str(path)]))
    with pytest.raises(fc.ConfigError) as refused:
        files.config_from_bytes(path.read_bytes(), "sent.toml")
    assert f"flexarm: error: {one_line(str(refused.value))}" == line.replace(str(path),
                                                                            "sent.toml")


@pytest.mark.parametrize("case", ["1e400", "not TOML", "over 1 MB", "a FIFO", "a directory",
                                  "a missing file"])
def test_serve_refuses_a_bad_config_as_simulate_does(case: str, tmp_path: Path) -> None:
    make, _ = HOSTILE_CONFIGS[case]
    path = make(tmp_path)
    expected = refusal(run_flexarm(["simulate", "--config", path]))
    assert refusal(run_flexarm(["serve", "--rerun", "off", "--config", path])) == expected
    both = run_flexarm(["serve", "--preset", "paper", "--config", path])
    assert "give at most one of --preset NAME or --config FILE" in refusal(both)


def test_serve_starts_every_tab_from_its_config_file(tmp_path: Path) -> None:
    mine = fc.replace_paths(fc.load_preset("paper"), {"name": "my-arm", "maneuver.delta": 0.25})
    path = tmp_path / "my-arm.toml"
    path.write_text(fc.config_to_toml(mine))
    tf = f"tf = {fc.simulate(mine).metrics.tf_s:.4f} s"
    with serve_flexarm("--config", str(path), log=tmp_path / "serve.log") as served:
        for _ in range(2):  # every tab
            with ViserTab(served.url) as tab:
                tab.wait_for(lambda tab=tab: tf in tab.text_containing("tf ="), "its run")
                preset = tab.find("Preset")
                props = tab.inputs()[preset]["props"]
                assert tab.value(preset) == "my-arm"
                assert tuple(props["options"]) == ("my-arm", *fc.preset_names())
                tab.send_update(tab.find("δ [s]"), {"value": "0.1"})
                tab.wait_for(lambda tab=tab: tf not in tab.text_containing("tf ="), "δ = 0.1")
                tab.send_update(tab.find("Reset to preset"), {"value": True})
                tab.wait_for(lambda tab=tab: tf in tab.text_containing("tf ="), "the reset")
    assert "Traceback" not in served.output()
