"""Rerun recordings: a round trip through rerun's own reader, `rerun rrd verify`, the
`flexarm record` command and the web viewer mode in headless Chromium."""

from __future__ import annotations

import dataclasses
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader, StoreEntry
from serving import FLEXARM, serve_flexarm
from viser_client import ViserTab

import flexarm_core as fc
from app.cli import main
from app.ports import free_port, port_is_free
from app.recording import BEAM_POINTS, recording_bytes, write_recording
from app.rerun_viewer import RerunOutput
from app.runs import MAX_KEPT, KeptRun
from app.style import KEPT
from flexarm_core.model import beam_points

RERUN = Path(sys.executable).with_name("rerun")
PAGE_TIMEOUT_MS = 30_000


@pytest.fixture(scope="module")
def result() -> fc.SimResult:
    return fc.simulate(fc.load_preset("paper"))


@pytest.fixture(scope="module")
def rrd(result: fc.SimResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "paper.rrd"
    write_recording(result, path)
    return path


def read_columns(path: Path, store: StoreEntry | None = None) -> dict[str, dict[str, list]]:
    """entity path -> column name -> values over all rows ("sim_time" in seconds), for the
    temporal data in time order; of the file's first recording unless another is named."""
    columns: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        entity = columns.setdefault(chunk.entity_path, {})
        for name, column in zip(batch.schema.names, batch.columns, strict=True):
            if name == "rerun.controls.RowId":
                continue
            values = ((np.asarray(column.cast(pa.int64())) / 1e9).tolist()
                      if name == "sim_time" else column.to_pylist())
            entity.setdefault(name, []).extend(values)
    for entity in columns.values():
        if "sim_time" in entity:
            order = np.argsort(entity["sim_time"], kind="stable")
            for name in entity:
                if len(entity[name]) == len(order):
                    entity[name] = [entity[name][i] for i in order]
    return columns


def expected_series(r: fc.SimResult) -> dict[str, np.ndarray]:
    series = {
        "/angles/shoulder/theta1": r.theta[:, 0], "/angles/shoulder/theta1_ref": r.theta_ref[:, 0],
        "/angles/elbow/theta2": r.theta[:, 1], "/angles/elbow/theta2_ref": r.theta_ref[:, 1],
        "/torques/shoulder/u1": r.torque[:, 0], "/torques/shoulder/u1_ref": r.torque_ref[:, 0],
        "/torques/elbow/u2": r.torque[:, 1], "/torques/elbow/u2_ref": r.torque_ref[:, 1],
        "/energy/liapunov": r.liapunov, "/energy/dissipation": r.dissipation,
        "/root_moment/estimate": r.root_moment, "/root_moment/reference": r.root_moment_ref,
        "/root_moment/true": r.root_moment_true,
        "/tip_deflection/link1": r.tip_deflection[:, 0],
        "/tip_deflection/link2": r.tip_deflection[:, 1],
    }
    for k in range(r.model.modes1.n):
        series[f"/modal/link1/a{k + 1}"] = r.q[:, r.model.link1_slice][:, k]
    for k in range(r.model.modes2.n):
        series[f"/modal/link2/b{k + 1}"] = r.q[:, r.model.link2_slice][:, k]
    return series


def test_round_trip_series_equal_the_result(rrd: Path, result: fc.SimResult) -> None:
    columns = read_columns(rrd)
    expected = expected_series(result)
    assert len(expected) == 15 + 4  # paper preset: 2 + 2 modes
    for path, values in expected.items():
        assert path in columns, f"{path} missing from the recording"
        entity = columns[path]
        times = np.array(entity["sim_time"])
        scalars = np.array([v[0] for v in entity["Scalars:scalars"]])
        assert len(scalars) == len(result.t), path
        np.testing.assert_allclose(times, result.t, rtol=0, atol=1e-9, err_msg=path)
        np.testing.assert_array_equal(scalars, values, err_msg=path)
        assert len(entity["SeriesLines:names"]) == 1 and entity["SeriesLines:names"][0][0]


def test_series_are_named_for_a_reader(rrd: Path) -> None:
    columns = read_columns(rrd)
    name = {path: c["SeriesLines:names"][0][0] for path, c in columns.items()
            if "SeriesLines:names" in c}
    assert name["/angles/shoulder/theta1"] == "shoulder θ1 [rad]"
    assert "ref" in name["/angles/shoulder/theta1_ref"]
    assert name["/energy/liapunov"].endswith("[J]")
    colors = {path: c["SeriesLines:colors"][0][0] for path, c in columns.items()
              if "SeriesLines:colors" in c}
    assert colors["/angles/shoulder/theta1"] != colors["/angles/shoulder/theta1_ref"]


def test_torque_peaks_are_the_actuator_limits(rrd: Path, result: fc.SimResult) -> None:
    columns = read_columns(rrd)
    for joint, peak in zip(("shoulder", "elbow"), result.config.maneuver.eta_ddot_max,
                           strict=True):
        for path, sign in ((f"/torques/{joint}/peak_upper", 1), (f"/torques/{joint}/peak_lower",
                                                                   -1)):
            values = [v[0] for v in columns[path]["Scalars:scalars"]]
            assert values == [sign * peak] * 2


def test_3d_arm_replays_the_deflected_beams(rrd: Path, result: fc.SimResult) -> None:
    columns = read_columns(rrd)
    beams = columns["/arm/beams"]
    strips = beams["LineStrips3D:strips"]
    assert 100 < len(strips) <= len(result.t)
    assert beams["sim_time"][-1] == pytest.approx(result.t[-1], abs=1e-9)
    link1, link2 = beam_points(result.model, result.q[-1], BEAM_POINTS)
    last = np.array(strips[-1])
    assert last.shape == (2, BEAM_POINTS, 3)
    np.testing.assert_allclose(last[0, :, :2], link1, atol=1e-6)
    np.testing.assert_allclose(last[1, :, :2], link2, atol=1e-6)
    np.testing.assert_allclose(columns["/arm/payload"]["Points3D:positions"][-1][0][:2],
                               link2[-1], atol=1e-6)
    ghost = np.array(columns["/arm/reference"]["LineStrips3D:strips"][-1])
    rigid_q = np.zeros_like(result.q[-1])
    rigid_q[:2] = result.theta_ref[-1]
    np.testing.assert_allclose(ghost[1, :, :2], beam_points(result.model, rigid_q,
                                                            BEAM_POINTS)[1], atol=1e-6)
    assert len(columns["/arm/hubs"]["Cylinders3D:centers"][-1]) == 2


def parameter_units(obj: object, prefix: str = "") -> dict[str, str]:
    """Dotted path -> unit of every documented parameter of a config."""
    units = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            units |= parameter_units(value, f"{prefix}{f.name}.")
        elif "doc" in f.metadata:
            units[prefix + f.name] = f.metadata.get("unit", "")
    return units


def test_configuration_document_lists_every_parameter(rrd: Path, result: fc.SimResult) -> None:
    columns = read_columns(rrd)
    doc = columns["/configuration"]["TextDocument:text"][0][0]
    assert columns["/configuration"]["TextDocument:media_type"][0][0] == "text/markdown"
    assert "paper" in doc and f"flexarm {fc.__version__}" in doc
    rows = {line.split(" | ")[0].strip("| `"): line.split(" | ")[1:]
            for line in doc.splitlines() if line.startswith("| `")}
    units = parameter_units(result.config)
    assert len(units) > 30 and set(units) == set(rows)
    for path, (shown, unit, _) in rows.items():
        assert unit.strip() == units[path], path
        value = result.config
        for name in path.split("."):
            value = getattr(value, name)
        if isinstance(value, float):  # exactly, not rounded for display
            assert float(shown) == value, path
    assert rows["arm.link1.EI"][:2] == ["9.35", "N m^2"]
    assert rows["controller.g12"][:2] == ["10.59233", "N m s/rad"]


def test_recording_is_named_and_has_a_blueprint(rrd: Path) -> None:
    reader = RrdReader(rrd)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    names = read_columns(rrd)["/__properties"]["RecordingInfo:name"]
    assert names[0][0].startswith("paper 20")


def recorded_runs(path: Path) -> list[tuple[str, dict[str, dict[str, list]]]]:
    """Each recording of a comparison: its name and its columns (`read_columns`), in the order
    of the places its name gives ("(2 of 3)"), which must be 1 to n."""
    runs = []
    for store in RrdReader(path).recordings():
        columns = read_columns(path, store)
        runs.append((columns["/__properties"]["RecordingInfo:name"][0][0], columns))
    runs.sort(key=lambda run: int(run[0].rsplit("(", 1)[1].split()[0]))
    assert [name.rsplit("(", 1)[1] for name, _ in runs] == [
        f"{i} of {len(runs)})" for i in range(1, len(runs) + 1)]
    return runs


def test_a_recording_with_kept_runs_holds_each_run_as_its_own_recording(
        result: fc.SimResult, tmp_path: Path) -> None:
    """One file, a recording per run (the current run first), every one whole, named by its
    label and place, all of one application, so laid out by its one blueprint."""
    slower = fc.simulate(fc.replace_path(fc.load_preset("paper"), "maneuver.delta", 0.2))
    path = tmp_path / "kept.rrd"
    path.write_bytes(recording_bytes(result, "δ = 0.1", [KeptRun("δ = 0.2", slower, KEPT[0])]))
    ok = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True,
                        text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    reader = RrdReader(path)
    stores = reader.recordings()
    assert len({store.recording_id for store in stores}) == 2
    assert len(reader.blueprints()) == 1
    assert {store.application_id for store in (*stores, *reader.blueprints())} == {"flexarm"}
    runs = recorded_runs(path)
    for (name, columns), run, label in zip(runs, (result, slower), ("δ = 0.1", "δ = 0.2"),
                                           strict=True):
        assert name.startswith(f"paper · {label} · 20"), name
        for entity, values in expected_series(run).items():
            scalars = [v[0] for v in columns[entity]["Scalars:scalars"]]
            np.testing.assert_array_equal(scalars, values, err_msg=f"{label}: {entity}")
        assert len(columns["/arm/beams"]["LineStrips3D:strips"]) > 100
        document = columns["/configuration"]["TextDocument:text"][0][0]
        delta = run.config.maneuver.delta
        assert f"- label: δ = {delta:g}".replace(".", "\\.") in document
        assert f"| `maneuver.delta` | {delta:g} |" in document


def test_record_vary_writes_a_comparison(tmp_path: Path, capsys) -> None:
    """`flexarm record --vary`: a recording per value, in order, each whole and named by its
    values; more runs than a comparison holds is exit 2."""
    path = tmp_path / "shapers.rrd"
    main(["record", "-o", str(path), "--preset", "paper", "--vary",
          "maneuver.shaper=none,zv,zvd"])
    runs = recorded_runs(path)
    assert len(runs) == 3
    for (name, columns), shaper in zip(runs, ("none", "zv", "zvd"), strict=True):
        assert name.startswith(f"paper · shaper = {shaper} · 20"), name
        run = fc.simulate(fc.replace_path(fc.load_preset("paper"), "maneuver.shaper", shaper))
        scalars = [v[0] for v in columns["/angles/shoulder/theta1"]["Scalars:scalars"]]
        np.testing.assert_array_equal(scalars, run.theta[:, 0])
    with pytest.raises(SystemExit) as exit_:
        main(["record", "-o", str(path), "--preset", "paper", "--vary",
              f"maneuver.delta=0:0.3:{2 + MAX_KEPT}"])
    assert exit_.value.code == 2 and f"at most {1 + MAX_KEPT}" in capsys.readouterr().err


def test_a_real_arm_run_records_commanded_torques_and_noisy_sensors(tmp_path: Path) -> None:
    """Beside the applied torques and the true state: what the controller asked for and what
    its sensors read."""
    run = fc.simulate(fc.replace_paths(fc.load_preset("paper"), {
        "controller.torque_limit": (0.5, 0.1), "controller.sensor_noise.encoder_deg": 0.01,
        "controller.sensor_noise.root_moment_nm": 0.001}))
    path = tmp_path / "real.rrd"
    write_recording(run, path)
    columns = read_columns(path)
    for entity, values in (("/torques/shoulder/u1_cmd", run.torque_commanded[:, 0]),
                           ("/torques/shoulder/u1", run.torque[:, 0]),
                           ("/sensors/shoulder/theta1", run.sensor_theta[:, 0]),
                           ("/sensors/root_moment", run.sensor_root_moment)):
        scalars = [v[0] for v in columns[entity]["Scalars:scalars"]]
        np.testing.assert_array_equal(scalars, values, err_msg=entity)
    assert np.max(np.abs(run.torque_commanded[:, 0])) > 0.5 >= np.max(np.abs(run.torque[:, 0]))


def test_each_recording_is_its_own(result: fc.SimResult, tmp_path: Path) -> None:
    ids = set()
    for i in range(2):
        path = tmp_path / f"{i}.rrd"
        path.write_bytes(recording_bytes(result))
        ids.add(RrdReader(path).recordings()[0].recording_id)
    assert len(ids) == 2


def test_recording_is_complete_and_verified(rrd: Path, tmp_path: Path) -> None:
    ok = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True,
                        timeout=60)
    assert ok.returncode == 0, ok.stderr
    truncated = tmp_path / "truncated.rrd"
    truncated.write_bytes(rrd.read_bytes()[: rrd.stat().st_size // 2])
    bad = subprocess.run([str(RERUN), "rrd", "verify", str(truncated)], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode != 0  # the check can fail


def test_record_command(tmp_path: Path) -> None:
    out = tmp_path / "cli.rrd"
    main(["record", "--preset", "paper", "-o", str(out)])
    assert "/angles/shoulder/theta1" in read_columns(out)


def test_record_command_names_the_bad_field(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[arm.link1]\nEI = -1.0\n")
    with pytest.raises(SystemExit) as exc:
        main(["record", "--config", str(bad), "-o", str(tmp_path / "x.rrd")])
    assert exc.value.code == 2
    assert "arm.link1.EI" in capsys.readouterr().err
    assert not (tmp_path / "x.rrd").exists()


def test_rerun_output_rejects_bad_modes_and_urls(monkeypatch: pytest.MonkeyPatch,
                                                 result: fc.SimResult) -> None:
    with pytest.raises(ValueError, match="web, spawn, connect, off"):
        RerunOutput("browser")
    with pytest.raises(ValueError, match="rerun\\+http://"):
        RerunOutput("connect", "http://127.0.0.1:9876/proxy")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        url = f"rerun+http://127.0.0.1:{s.getsockname()[1]}/proxy"
    with pytest.raises(RuntimeError, match="no rerun viewer is listening"):
        RerunOutput("connect", url)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform == "linux":
        with pytest.raises(RuntimeError, match="needs a display"):
            RerunOutput("spawn")
    off = RerunOutput("off")
    off.send(result)
    assert off.viewer_url is None and off.grpc_url is None


@pytest.fixture(scope="module")
def web_output() -> Iterator[RerunOutput]:
    output = RerunOutput("web")
    try:
        yield output
    finally:
        output.close()


def listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of the sockets listening on a TCP port."""
    addresses = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:
                addresses.add(address)
    return addresses


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_web_servers_listen_on_loopback_only(web_output: RerunOutput) -> None:
    assert web_output.grpc_url is not None and web_output.viewer_url is not None
    grpc_port = int(web_output.grpc_url.split(":")[2].split("/")[0])
    web_port = int(web_output.viewer_url.split(":")[2].split("/")[0])
    for port in (grpc_port, web_port):
        assert listening_addresses(port) == {"0100007F"}  # 127.0.0.1, nothing else


@pytest.mark.browser
def test_web_viewer_serves_on_loopback_and_loads(web_output: RerunOutput, result: fc.SimResult,
                                                 browser: object) -> None:
    url = web_output.viewer_url
    assert url is not None and url.startswith("http://127.0.0.1:")
    assert web_output.grpc_url is not None and web_output.grpc_url.startswith(
        "rerun+http://127.0.0.1:")
    page = browser.new_page()
    try:
        with page.expect_request(lambda r: "MessageProxyService/ReadMessages" in r.url,
                                 timeout=PAGE_TIMEOUT_MS) as proxy_request:
            response = page.goto(url, timeout=PAGE_TIMEOUT_MS)
        assert response is not None and response.status == 200
        assert page.title() == "Rerun Viewer"
        page.wait_for_selector("canvas", state="visible", timeout=PAGE_TIMEOUT_MS)
        grpc_port = web_output.grpc_url.split(":")[2].split("/")[0]
        assert proxy_request.value.url.startswith(f"http://127.0.0.1:{grpc_port}/")
        web_output.send(result)  # to the connected viewer, within FLUSH_TIMEOUT_S
        web_output.send(result)  # a second run, a second recording
    finally:
        page.close()


def test_connect_sends_to_a_running_server(web_output: RerunOutput,
                                           result: fc.SimResult) -> None:
    assert web_output.grpc_url is not None
    connected = RerunOutput("connect", web_output.grpc_url)
    assert connected.viewer_url == web_output.grpc_url
    connected.send(result)


@pytest.mark.browser
@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_a_shared_explorer_links_each_browser_to_the_viewer_at_its_own_address(
        browser: object, tmp_path: Path) -> None:
    """`serve --host 0.0.0.0 --rerun web`: the viewer listens on every interface too, and a
    browser that opened the explorer at 127.0.0.2 (standing in for the instructor's address on
    the classroom network; tests send traffic to loopback only) gets a viewer link at
    127.0.0.2 that loads and reads its data there. The startup message lists the viewer."""
    with serve_flexarm(host="0.0.0.0", rerun="web", log=tmp_path / "serve.log") as served:
        page = browser.new_page()
        try:
            page.goto(f"http://127.0.0.2:{served.port}", timeout=PAGE_TIMEOUT_MS)
            link = page.get_by_role("link",
                                    name="Open the Rerun viewer (every run is a recording)")
            href = link.get_attribute("href", timeout=PAGE_TIMEOUT_MS)
            assert href is not None and href.startswith("http://127.0.0.2:")
            web_port = int(href.split(":")[2].split("/")[0])
            data = unquote(href.partition("?url=")[2])
            assert data.startswith("rerun+http://127.0.0.2:")
            grpc_port = int(data.split(":")[2].split("/")[0])
            for listening in (web_port, grpc_port):
                assert listening_addresses(listening) == {"00000000"}  # 0.0.0.0
            with page.expect_request(lambda r: "MessageProxyService/ReadMessages" in r.url,
                                     timeout=PAGE_TIMEOUT_MS) as proxy_request:
                response = page.goto(href, timeout=PAGE_TIMEOUT_MS)
            assert response is not None and response.status == 200
            assert proxy_request.value.url.startswith(f"http://127.0.0.2:{grpc_port}/")
            assert f":{web_port}/?url=" in served.output()  # printed for the class
        finally:
            page.close()


def free_pair(host: str) -> int:
    """A port P free on `host` with P + 1 free too (the web viewer's and its data's)."""
    for _ in range(100):
        port = free_port(host)
        if port < 65535 and port_is_free(host, port + 1):
            return port
    raise RuntimeError(f"no two free ports in a row on {host}")


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_an_explorer_on_one_address_starts_its_viewer_there_on_the_port_given(
        tmp_path: Path) -> None:
    """`serve --host 127.0.0.2 --rerun web --rerun-port P` (127.0.0.2 stands in for the
    instructor's classroom address): the explorer, the web viewer (P) and its data (P + 1)
    listen on that address alone, the viewer link says so, and a tab there runs."""
    port = free_pair("127.0.0.2")
    with serve_flexarm("--rerun-port", str(port), host="127.0.0.2", rerun="web",
                       log=tmp_path / "serve.log") as served:
        assert served.url.startswith("http://127.0.0.2:")
        link = f"rerun viewer: http://127.0.0.2:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.2%3A" \
               f"{port + 1}%2Fproxy"
        assert link in served.output()
        at_127_0_0_2 = "0200007F"  # /proc/net/tcp's hex, little-endian
        for listening in (served.port, port, port + 1):
            assert listening_addresses(listening) == {at_127_0_0_2}
        with ViserTab(served.url) as tab:
            tab.wait_for(lambda: "Simulated in" in (tab.text_containing("flexarm-status")
                                                    or ""), "the first run")


def test_a_rerun_port_in_use_is_refused_in_one_line(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([str(FLEXARM), "serve", "--rerun-port", str(port), "--port",
                               str(free_port())], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip() == (f"flexarm: error: --rerun-port: port {port} is in use on "
                                   "127.0.0.1 (the web viewer takes --rerun-port and its data "
                                   "the port after it)")
