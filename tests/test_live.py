"""The live page (spacehil.live): the ring, and the page in headless Chromium while runs go on.

The browser tests drive Debian's ``/usr/bin/chromium`` through Playwright
(``.ci/run`` installs it); without it they are skipped, saying so. Every
socket is on 127.0.0.1 with a free port; every wait is bounded.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from netutil import free_udp_port
from spacehil.live import ring as R
from spacehil.logcols import col, n_columns
from spacehil.rt.log import read_log
from spacehil.rt.monitor import OPERATOR_STOP, reason_name

ROOT = Path(__file__).resolve().parents[1]
WALL = ROOT / "scenarios" / "virtual_wall.toml"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
START_TIMEOUT_S = 150.0  # a cold numba cache compiles the controller first


# -- the ring, without a browser --------------------------------------------------------


def _fake_log(n):
    log = np.full((n, n_columns()), np.nan)
    log[:, col("t_s")] = np.arange(n) * 1e-3
    log[:, col("mea_Fx_N")] = np.arange(n) * 2.0
    return log


def test_ring_carries_rows_counters_and_the_stop_request(tmp_path):
    ring = R.TelemetryRing(tmp_path / "ring", capacity=64)
    reader = R.TelemetryRing(tmp_path / "ring")
    h = ring.header
    h[R.H_PERIOD_NS] = 1_000_000
    log = _fake_log(40)
    i_t, i_f = R.FIELDS.index("t_s"), R.FIELDS.index("mea_Fx_N")
    i_p = R.FIELDS.index("penetration_m")
    # the SimDriver's facility row fills the simulation-only fields the log leaves NaN
    sim = np.full((1, n_columns()), np.nan)
    sim[0, col("penetration_m")] = 1.5e-3
    sim[0, col("mea_Fx_N")] = -1.0  # not a simulation-only field: never taken
    mask = np.array([int(f in R.SIM_FIELDS) for f in R.FIELDS], dtype=np.int64)
    # 10 cycles of 3 rows; cycle 4 replies late, cycle 7 has a stale sensor and a lost packet
    for c in range(10):
        t_recv = c * 1_000_000
        t_reply = t_recv + (2_000_000 if c == 4 else 20_000)
        tick = c + (1 if c >= 7 else 0)
        R.publish_rows(log, 3 * c, 3 * c + 3, ring.cols, h, ring.data, sim, mask, t_recv,
                       t_reply, t_recv, 0, 1 if c == 7 else 0, 1, tick)  # fmt: skip
    assert int(h[R.H_SEQ]) == 30 and int(h[R.H_CYCLES]) == 10 and int(h[R.H_TICKS]) == 30
    assert int(h[R.H_LATE]) == 1 and int(h[R.H_SENSOR_GAPS]) == 1 and int(h[R.H_MISSED]) == 1
    assert int(h[R.H_DEADLINE]) == 1  # the late reply is past its deadline + one cycle
    rows = reader.read_new()  # running: one row held back
    assert rows.shape == (29, len(R.FIELDS))
    np.testing.assert_array_equal(rows[:, i_t], log[:29, col("t_s")])
    np.testing.assert_array_equal(rows[:, i_f], log[:29, col("mea_Fx_N")])
    assert np.all(rows[:, i_p] == 1.5e-3)
    h[R.H_STATE] = R.STATE_FINISHED
    rows = reader.read_new()
    assert rows.shape[0] == 1 and rows[0, i_t] == log[29, col("t_s")]
    # more than the capacity written between two reads: only the newest survive, in order
    big = _fake_log(200)
    R.publish_rows(big, 0, 200, ring.cols, h, ring.data, sim, mask, 0, 0, 0, 0, 0, 0, 0)
    rows = reader.read_new()
    assert rows.shape[0] <= 64 and rows[-1, i_t] == big[199, col("t_s")]
    assert np.all(np.diff(rows[:, i_t]) > 0)
    assert not ring.stop_requested()
    reader.request_stop()
    assert ring.stop_requested()
    reader.close()
    ring.close()
    assert not (tmp_path / "ring").exists()


def test_the_reader_drops_the_rows_a_publish_in_flight_may_overwrite(tmp_path):
    # robot-paced with catch-up a publish stores up to H_MAX_ROWS rows before it counts them:
    # while running, that many of the oldest rows may be half overwritten and are not read
    ring = R.TelemetryRing(tmp_path / "ring", capacity=64)
    reader = R.TelemetryRing(tmp_path / "ring")
    h = ring.header
    assert int(h[R.H_MAX_ROWS]) == 1  # one row per publish unless told (the emulator's probe)
    h[R.H_MAX_ROWS] = 16
    log = _fake_log(60)
    sim = np.full((1, n_columns()), np.nan)
    mask = np.zeros(len(R.FIELDS), dtype=np.int64)
    R.publish_rows(log, 0, 60, ring.cols, h, ring.data, sim, mask, 0, 0, 0, 0, 0, 1, 0)
    rows = reader.read_new()  # seq 60: rows < 60 - 64 + 16 = 12 may be overwritten
    i_t = R.FIELDS.index("t_s")
    np.testing.assert_array_equal(rows[:, i_t], log[12:59, col("t_s")])
    h[R.H_STATE] = R.STATE_FINISHED  # final: no publish in flight, the held-back row comes
    rows = reader.read_new()
    np.testing.assert_array_equal(rows[:, i_t], log[59:60, col("t_s")])
    reader.close()
    ring.close()


def test_ring_files_of_a_dead_creator_are_removed(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(30)
    names = {
        "dead": f"spacehil-live-{dead.pid}-0123abcd",
        "dead_json": f"spacehil-live-{dead.pid}-0123abcd.json",
        "mine": f"spacehil-live-{os.getpid()}-0123abcd",
        "parent": f"spacehil-live-{os.getppid()}-0123abcd",
        "other": f"spacehil-live-{dead.pid}-notaring",
    }
    for n in names.values():
        (tmp_path / n).write_bytes(b"x")
    removed = R.remove_stale_rings(tmp_path)
    assert sorted(p.name for p in removed) == sorted([names["dead"], names["dead_json"]])
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {names["mine"], names["parent"], names["other"]}


def test_a_browser_that_stops_reading_is_dropped_and_others_are_served(tmp_path, wall_scenario):
    import socket

    from spacehil.live import server as S

    assert S._Handler.timeout == S.CLIENT_TIMEOUT_S  # every connection has the socket timeout
    ring = R.TelemetryRing(tmp_path / "ring", capacity=16384)
    rng = np.random.default_rng(0)
    log = rng.normal(size=(12000, n_columns()))  # 12 s of 1 kHz rows: a large snapshot
    log[:, col("t_s")] = np.arange(12000) * 1e-3
    sim = np.full((1, n_columns()), np.nan)
    mask = np.zeros(len(R.FIELDS), dtype=np.int64)
    R.publish_rows(log, 0, 12000, ring.cols, ring.header, ring.data, sim, mask, 0, 0, 0, 0, 0, 1,
                   0)  # fmt: skip
    ring.header[R.H_STATE] = R.STATE_RUNNING
    hub = S.LiveHub(R.TelemetryRing(tmp_path / "ring"), wall_scenario, "hil", truth=False)
    hub.poll()  # the history: about 1200 plotted samples of 9 series
    assert len(hub.snapshot()) > 100_000
    httpd = S.make_server(hub, "127.0.0.1", 0)
    host, port = httpd.server_address[:2]
    base = f"http://{host}:{port}/"
    threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.1},
                     daemon=True).start()  # fmt: skip
    pusher = threading.Thread(target=hub.run, daemon=True)
    pusher.start()
    stuck = socket.socket()
    try:
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a small window
        stuck.settimeout(10.0)
        stuck.connect((host, port))
        stuck.sendall(f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
        # (then never reads)
        t_conn = time.monotonic()

        def clients(bound_s: float, until) -> int:
            t_end = time.monotonic() + bound_s
            n = _get(base + "api/state")["status"]["clients"]
            while not until(n) and time.monotonic() < t_end:
                time.sleep(0.1)
                n = _get(base + "api/state")["status"]["clients"]
            return n

        assert clients(10.0, lambda n: n >= 1) == 1
        # another browser meanwhile: its snapshot and updates come
        kinds = []
        with urllib.request.urlopen(base + "events", timeout=10) as r:
            while len(kinds) < 3:
                line = r.readline()
                assert line, "the stream ended"
                if line.startswith(b"data: "):
                    kinds.append(json.loads(line[6:])["type"])
        assert kinds == ["snapshot", "update", "update"]
        with urllib.request.urlopen(base, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
        # the one that stopped reading is dropped: its write timed out (generous bound)
        assert clients(S.CLIENT_TIMEOUT_S + 30.0, lambda n: n == 0) == 0
        t_drop = time.monotonic() - t_conn
        assert hub.errors == 0
        # its connection was closed: reading now gets the buffered bytes, then the end
        got, t_end = 0, time.monotonic() + 20.0
        while time.monotonic() < t_end:
            try:
                b = stuck.recv(1 << 16)
            except ConnectionResetError:
                break
            if not b:
                break
            got += len(b)
        else:
            pytest.fail("the stalled connection was not closed")
        print(f"stalled client dropped {t_drop:.1f} s after it connected ({got} bytes buffered)")
    finally:
        stuck.close()
        hub.closed.set()
        pusher.join(5.0)
        httpd.shutdown()
        httpd.server_close()
        hub.ring.close()
        ring.close()


def test_only_the_page_itself_can_stop_the_run_and_bad_requests_are_answered(
    tmp_path, wall_scenario, capfd
):
    """Another site's page (a simple cross-origin POST, a DNS-rebinding Host) cannot
    stop the run or read it; a malformed request gets an answer, not a traceback."""
    import http.client

    from spacehil.live import server as S

    ring = R.TelemetryRing(tmp_path / "ring", capacity=1024)
    hub = S.LiveHub(R.TelemetryRing(tmp_path / "ring"), wall_scenario, "hil", truth=False)
    httpd = S.make_server(hub, "127.0.0.1", 0)
    host, port = httpd.server_address[:2]
    threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.1},
                     daemon=True).start()  # fmt: skip
    own = f"127.0.0.1:{port}"

    def ask(method, path, headers=None, body=None):
        c = http.client.HTTPConnection(host, port, timeout=5)
        try:
            c.putrequest(method, path, skip_host=True)
            for k, v in {"Host": own, **(headers or {})}.items():
                c.putheader(k, v)
            c.endheaders(body)
            r = c.getresponse()
            return r.status, r.read()
        finally:
            c.close()

    json_ = {"Content-Type": "application/json"}
    try:
        assert ask("GET", "/api/state")[0] == 200
        assert ask("GET", "/api/state", {"Host": f"evil.example:{port}"})[0] == 403
        assert ask("GET", "/api/state", {"Host": f"rig-pc:{port}"})[0] == 403
        httpd.given_host = "rig-pc"  # as if served with --host rig-pc (a loopback name)
        assert ask("GET", "/api/state", {"Host": f"rig-pc:{port}"})[0] == 200
        assert ask("POST", "/stop", {"Host": f"evil.example:{port}", **json_}, b"{}")[0] == 403
        assert ask("POST", "/stop", {"Content-Type": "text/plain"}, b"x")[0] == 403
        assert ask("POST", "/stop", {"Origin": "http://evil.example", **json_}, b"{}")[0] == 403
        assert ask("GET", "/stop")[0] == 404
        assert ask("POST", "/stop", {"Content-Length": "abc", **json_})[0] == 400
        assert ask("POST", "/stop", {"Content-Length": "99999", **json_})[0] == 413
        assert not ring.header[R.H_STOP_REQ]  # none of those stopped anything
        status, body = ask("POST", "/stop", {"Origin": f"http://{own}", **json_}, b"{}")
        assert status == 200 and json.loads(body)["stop_requested"]
        assert ring.header[R.H_STOP_REQ] and hub.stop_requests == 1
        err = capfd.readouterr().err
        assert "spacehil live: stop requested from 127.0.0.1 (request 1)" in err
        assert "Traceback" not in err
    finally:
        httpd.shutdown()
        httpd.server_close()
        hub.ring.close()
        ring.close()


def test_an_error_in_an_update_is_logged_and_the_updates_go_on(
    tmp_path, wall_scenario, monkeypatch, capsys
):
    from spacehil.live import server as S

    ring = R.TelemetryRing(tmp_path / "ring", capacity=64)
    hub = S.LiveHub(R.TelemetryRing(tmp_path / "ring"), wall_scenario, "hil", truth=False)
    real_poll, calls = hub.poll, []

    def flaky_poll():
        calls.append(1)
        if len(calls) <= 3:
            raise RuntimeError("a bad row")
        if len(calls) >= 6:
            hub.closed.set()
        return real_poll()

    monkeypatch.setattr(hub, "poll", flaky_poll)
    c = hub.subscribe()
    t = threading.Thread(target=hub.run, daemon=True)
    t.start()
    t.join(10.0)
    assert not t.is_alive() and len(calls) == 6 and hub.errors == 3
    err = capsys.readouterr().err
    assert err.count("update failed") == 1 and "RuntimeError: a bad row" in err  # rate-limited
    msgs = [c.q.get_nowait() for _ in range(c.q.qsize())]
    assert b'"type":"snapshot"' in msgs[0] and len(msgs) == 4  # the snapshot, 3 updates
    hub.ring.close()
    ring.close()


def test_the_web_process_drops_an_inherited_realtime_policy():
    code = (
        "import os\n"
        "from spacehil.live.server import _leave_realtime_policy\n"
        "try:\n"
        "    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))\n"
        "except OSError as e:\n"
        "    print('refused', e); raise SystemExit(0)\n"
        "before = os.sched_getscheduler(0)\n"
        "_leave_realtime_policy()\n"
        "print(before, os.sched_getscheduler(0))\n"
    )
    if not hasattr(os, "sched_setscheduler"):
        pytest.skip("no os.sched_setscheduler here")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()  # fmt: skip
    if out[0] == "refused":
        pytest.skip("SCHED_FIFO refused here: " + " ".join(out[1:]))
    assert out == [str(os.SCHED_FIFO), str(os.SCHED_OTHER)]


class _StubLive:
    """What run_hil calls on a live session, recorded in order."""

    def __init__(self, calls, fail_start=False):
        self.calls, self.fail_start, self.ring = calls, fail_start, None

    def start(self):
        self.calls.append("live.start")
        if self.fail_start:
            raise OSError("cannot start the page")
        self.ring = object()
        return "http://127.0.0.1:0/"

    def bind(self, log, robot, period_ns, n_per, driver=None, max_rows=None):
        self.calls.append("live.bind")
        self.max_rows = max_rows
        self.sim_row = getattr(driver, "_scratch", None)  # the SimDriver's, once it is open

    def stop_requested(self):
        return False

    def publish(self, *args):
        pass

    def finish(self, summary):
        self.calls.append("live.finish")

    def close(self, hold_s=0.5):
        self.calls.append("live.close")


def test_run_hil_binds_the_page_before_the_realtime_setup_and_undoes_it_on_error(
    tmp_path, wall_scenario, monkeypatch
):
    import signal as sig

    from spacehil.rt import runner
    from spacehil.rt.simdriver import SimDriver

    calls = []

    class Setup(runner.RealtimeSetup):
        def apply(self):
            calls.append("rt.apply")
            return self

        def restore(self):
            calls.append("rt.restore")

    monkeypatch.setattr(runner, "RealtimeSetup", Setup)
    live = _StubLive(calls)
    runner.run_hil(wall_scenario, SimDriver(wall_scenario), 0.02, tmp_path / "a", live=live)
    order = [calls.index(k) for k in ("live.start", "live.bind", "rt.apply", "rt.restore")]
    assert order == sorted(order) and "live.close" not in calls  # the caller closes it
    assert live.max_rows == 1  # clock-paced: one cycle of one tick per publish
    assert isinstance(live.sim_row, np.ndarray)  # bound to the opened driver's facility row
    # the page cannot start: nothing real-time was applied, the driver and SIGINT are as before
    calls.clear()
    handler = sig.getsignal(sig.SIGINT)
    drv = SimDriver(wall_scenario)
    with pytest.raises(OSError, match="cannot start the page"):
        runner.run_hil(wall_scenario, drv, 0.02, tmp_path / "b", live=_StubLive(calls, True))
    assert "rt.apply" not in calls and "live.close" in calls  # started here: closed here
    assert sig.getsignal(sig.SIGINT) is handler and not drv._open
    # a page the caller started stays the caller's when the driver cannot open

    class NoRig(SimDriver):
        def open(self):
            raise OSError("no rig")

    calls.clear()
    page = _StubLive(calls)
    page.ring = object()
    with pytest.raises(OSError, match="no rig"):
        runner.run_hil(wall_scenario, NoRig(wall_scenario), 0.02, tmp_path / "c", live=page)
    assert not [c for c in calls if c.startswith("live.") or c == "rt.apply"]  # only restore


def test_a_port_in_use_is_a_clear_error(wall_scenario):
    import socket

    from spacehil.errors import ConfigError
    from spacehil.live import LiveSession

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        page = LiveSession(wall_scenario, "127.0.0.1", port, truth=False)
        with pytest.raises(ConfigError, match=f"127.0.0.1:{port}.*(in use|Address)"):
            page.start()
    assert page.ring is None  # the ring file was removed
    with pytest.raises(ConfigError, match="--port"):
        LiveSession(wall_scenario, port=70000)


def test_a_page_that_does_not_start_in_time_says_the_timeout(wall_scenario):
    from spacehil.errors import ConfigError
    from spacehil.live import LiveSession

    page = LiveSession(wall_scenario, "127.0.0.1", 0, truth=False, start_timeout_s=0.01)
    with pytest.raises(ConfigError, match=r"did not start in 0\.01 s"):
        page.start()
    assert page.ring is None and page.process.poll() is not None  # ended, its files removed


@pytest.fixture(scope="module")
def wall_scenario():
    from spacehil.config import load_scenario

    return load_scenario(WALL)


def test_live_without_realtime_is_refused():
    from typer.testing import CliRunner

    from spacehil.cli import app

    res = CliRunner().invoke(app, ["run", str(WALL), "--live"])
    assert res.exit_code == 2 and "--live needs --realtime" in res.output


def test_operator_stop_has_its_own_code():
    assert OPERATOR_STOP == 110 and reason_name(OPERATOR_STOP) == "OPERATOR_STOP"


# -- runs with their page ------------------------------------------------------------------


# This VM stalls now and then for tens of milliseconds; a clock-paced run then finds its robot
# data 20 ticks old and the monitor stops it (STALE_ROBOT, as it should on a rig: tested in
# test_rt_*). The page's tests are about the page, so the long runs allow 1 s (`hil
# --max-age-ticks`); the short safety-stop run stays on `run --realtime --live`.
HIL_TOLERANT = ["hil", str(WALL), "--max-age-ticks", "1000"]


class _Run:
    """``spacehil run virtual_wall --realtime --live --port 0`` (or ``hil``) in a subprocess."""

    def __init__(self, out: Path, *extra: str, cmd: list[str] | None = None, hil=False):
        self.out = out
        if cmd is None:
            head = HIL_TOLERANT if hil else ["run", str(WALL), "--realtime"]
            cmd = [sys.executable, "-m", "spacehil.cli", *head, "--live", "--port", "0",
                   "--out", str(out), *extra]  # fmt: skip
        self.p = subprocess.Popen(
            cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.err: list[str] = []
        self.outl: list[str] = []
        self._url = threading.Event()
        self.url = None
        threading.Thread(target=self._read, args=(self.p.stderr, self.err), daemon=True).start()
        threading.Thread(target=self._read, args=(self.p.stdout, self.outl), daemon=True).start()

    def _read(self, stream, lines):
        for line in stream:
            lines.append(line)
            m = re.search(r"live page at (http://\S+/)", line)
            if m:
                self.url = m.group(1)
                self._url.set()

    def wait_url(self) -> str:
        t_end = time.monotonic() + START_TIMEOUT_S
        while not self._url.wait(0.2):
            if self.p.poll() is not None or time.monotonic() > t_end:
                self.kill()
                pytest.fail("no live page: " + "".join(self.err[-20:]))
        return self.url

    def wait(self, timeout=90.0) -> int:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail("the run did not end: " + "".join(self.err[-20:]))

    def interrupt(self):
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(10)

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


def test_killing_the_web_process_leaves_the_run_going_and_its_log_complete(tmp_path):
    run = _Run(tmp_path / "run", "--set", "duration_s=6.0", hil=True)
    url = run.wait_url()
    t_end = time.monotonic() + START_TIMEOUT_S
    st = _get(url + "api/state")
    while st["status"]["samples"] < 1000 and time.monotonic() < t_end:  # 1 s into the run
        time.sleep(0.05)
        st = _get(url + "api/state")
    assert 1000 <= st["status"]["samples"] < 6000, st["status"]  # mid-run
    os.kill(st["pid"], signal.SIGKILL)
    rc = run.wait()
    assert rc == 0, "".join(run.err)
    s = run.summary()
    assert not s["safety_stop"] and s["ticks"] == 6000, (s["status"], s["ticks"])
    log = read_log(run.out)
    t = log.columns["t_s"]
    assert t.size == 6000 and np.all(np.diff(t) > 0)
    assert math.isclose(t[-1], 5.999, abs_tol=1e-9)
    assert any("had ended" in line for line in run.err)


# -- in the browser -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium; .ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    pw = sync_api.sync_playwright().start()
    b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
    yield b
    b.close()
    pw.stop()


def _artefact(png: Path) -> None:
    dest = os.environ.get("SPACEHIL_ARTEFACTS")
    if dest:
        Path(dest).mkdir(parents=True, exist_ok=True)
        shutil.copy(png, Path(dest) / png.name)


@pytest.fixture(scope="module")
def page_run(browser, tmp_path_factory):
    """One long run, its page open: loads, updates, screenshot, then Stop (in that order)."""
    out = tmp_path_factory.mktemp("live") / "run"
    run = _Run(out, "--strategy", "paper", "--set", "duration_s=40.0", hil=True)
    url = run.wait_url()
    page = browser.new_page(viewport={"width": 1500, "height": 900})
    page.goto(url, timeout=20_000)
    yield run, page
    page.close()
    run.interrupt()
    run.wait()


def test_the_page_loads(page_run):
    run, page = page_run
    assert page.title() == "spacehil live"
    # the URL comes before the run compiles or loads its kernels: a cold cache takes a while
    page.wait_for_function(
        "window.live && window.live.state === 'running'", timeout=START_TIMEOUT_S * 1000
    )
    assert page.locator("#stop").is_enabled()
    assert page.locator("#run").inner_text().startswith("virtual_wall")
    assert page.locator(".uplot").count() == 4


def test_traces_update_while_the_run_goes_on(page_run):
    run, page = page_run
    page.wait_for_function("window.live.points > 0", timeout=20_000)
    n1, t1 = page.evaluate("[window.live.points, window.live.t_last]")
    page.wait_for_function(f"window.live.points > {n1 + 100}", timeout=20_000)
    n2, t2 = page.evaluate("[window.live.points, window.live.t_last]")
    assert n2 > n1 and t2 > t1
    assert run.p.poll() is None  # still running
    # the run reaches the wall (10 mm at 20 mm/s): a collision appears in the table
    page.wait_for_function("window.live.collisions.length >= 1", timeout=30_000)
    row = page.evaluate("window.live.collisions[0]")
    # the paper's strategy renders the wall nearly passive (offline: CoV 0.96, 102 N)
    assert 0.8 < row["cov"] < 1.1 and 80.0 < row["peak"] < 125.0
    # and identifies its stiffness (70 N/mm) within a few per cent
    page.wait_for_function("window.live.ident && window.live.ident.n >= 1", timeout=10_000)
    ident = page.evaluate("window.live.ident")
    assert abs(ident["k_mean"] - 70e3) < 0.05 * 70e3 and ident["updates"] > 0


def test_a_screenshot_is_saved(page_run, tmp_path):
    run, page = page_run
    png = tmp_path / "live_page_running.png"
    page.screenshot(path=str(png), full_page=True)
    assert png.stat().st_size > 20_000
    _artefact(png)


def test_the_stop_button_stops_the_run_and_the_log_says_so(page_run):
    run, page = page_run
    page.click("#stop")
    page.wait_for_function("window.live.state === 'safety stop'", timeout=20_000)
    assert page.locator("#state").inner_text().endswith("OPERATOR_STOP")
    assert "Stop" in page.locator("#reason").inner_text()
    assert page.locator("#stop").is_disabled()
    assert run.wait() == 0
    s = run.summary()
    assert s["safety_stop"] and s["realtime"]["safety_stop_code"] == "OPERATOR_STOP", s["status"]
    assert s["ticks"] < 40_000
    c = read_log(run.out).columns
    assert c["cmd_stop"][-1] == 1 and c["cmd_reason"][-1] == OPERATOR_STOP


def test_a_safety_stop_shows_its_reason(browser, tmp_path):
    run = _Run(tmp_path / "run", "--set", "safety.max_force_N=40.0", "--live-hold", "60")
    url = run.wait_url()
    page = browser.new_page(viewport={"width": 1500, "height": 900})
    try:
        page.goto(url, timeout=20_000)
        page.wait_for_function("window.live && window.live.state === 'safety stop'",
                               timeout=START_TIMEOUT_S * 1000)  # fmt: skip
        assert page.evaluate("window.live.code") == "SAFETY_FORCE"
        assert "force" in page.locator("#reason").inner_text()
        png = tmp_path / "live_page_safety_stop.png"
        page.screenshot(path=str(png), full_page=True)
        _artefact(png)
    finally:
        page.close()
        run.interrupt()
    assert run.wait() == 0
    s = run.summary()
    assert s["safety_stop"] and s["realtime"]["safety_stop_code"] == "SAFETY_FORCE", s["status"]


def test_emulate_live_shows_the_emulated_rig_and_its_stop_ends_it(tmp_path):
    cmd = [sys.executable, "-m", "spacehil.cli", "emulate", str(WALL), "--rsi-peer",
           f"127.0.0.1:{free_udp_port()}", "--netft-bind", "127.0.0.1:0", "--duration", "30",
           "--live", "--port", "0", "--live-hold", "0"]  # fmt: skip
    run = _Run(tmp_path, cmd=cmd)
    url = run.wait_url()
    t_end = time.monotonic() + START_TIMEOUT_S
    st = _get(url + "api/state")["status"]
    while st["samples"] < 20 and time.monotonic() < t_end:
        time.sleep(0.2)
        st = _get(url + "api/state")["status"]
    assert st["mode"] == "emulate" and st["state"] == "running" and st["samples"] >= 20
    assert st["ticks"] > 0  # the facility's samples, from the emulator's counters
    req = urllib.request.Request(url + "stop", data=b"{}", method="POST",
                                 headers={"Content-Type": "application/json"})  # fmt: skip
    with urllib.request.urlopen(req, timeout=5) as r:
        assert json.loads(r.read())["stop_requested"]
    assert run.wait(30) == 0
    assert any("stopped from the live page" in line for line in run.outl)
