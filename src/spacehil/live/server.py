"""The web process of the live page: reads the telemetry ring, serves the page, pushes updates.

Started by :class:`~spacehil.live.session.LiveSession` as
``python -m spacehil.live.server --ring PATH --scenario JSON [--host H] [--port P]``,
niced and kept off the loop's CPU (``--avoid-cpu``). It never writes
anything the loop reads but the Stop request.

Endpoints (all on ``--host``, default ``127.0.0.1``):

=================  =====  ==========================================================
path               verb   what
=================  =====  ==========================================================
``/``              GET    the page (``static/index.html``)
``/static/NAME``   GET    its script, style sheet and uPlot (shipped in the package)
``/events``        GET    server-sent events: a snapshot of the last
                          :data:`WINDOW_S` s, then one update every
                          :data:`PUSH_PERIOD_S` (25 Hz)
``/api/state``     GET    the current status, collisions and identification (JSON)
``/stop``          POST   ask for the operator's safe stop (the only action there is)
=================  =====  ==========================================================

Each update holds the new samples, decimated to :data:`PLOT_RATE_HZ`,
projected on the contact normal ``n`` (the direction of the initial
relative velocity, the approach direction), and the status bar's
counters, the collision table and the identified values. Collisions are
found on the full-rate samples with the offline definitions
(:class:`spacehil.metrics.CollisionTracker`, the log's contact gate; for the
emulator, which has no controller, the same hysteresis on ``||F_mea||``);
the truth's collisions come from the ground truth
(:func:`spacehil.session.simulate_scenario_truth`), simulated here in a
thread when the run starts. A browser that stops reading is disconnected:
each connection has a :data:`CLIENT_TIMEOUT_S` socket timeout, so a write
to it that cannot go on for that long ends it (and one whose queue of
:data:`CLIENT_QUEUE` updates filled is dropped when its write returns); its
page reconnects and gets a fresh snapshot. Another browser's connection is
served meanwhile (a thread each). An error while reading the ring or
building an update is written to stderr (the first, then at most one line
every :data:`ERROR_LOG_PERIOD_S`) and the updates go on. The process ends
on SIGTERM, or when the runner's process is gone.

What another site could do is refused: served on a loopback address, a
request whose ``Host`` is not a loopback name with the page's port gets 403
(or the address or name it was given; a DNS-rebinding page cannot read the
telemetry), and ``POST /stop`` needs
``Content-Type: application/json`` and an ``Origin``, if any, of the page's
own host (another site's page cannot send it without the browser asking
first, which the server does not answer). A malformed ``Content-Length`` is
400, a body over 4 KiB 413; a client that hangs up is not an error. Each
stop request is written to stderr with the address it came from and its
count.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import queue
import signal
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

import numpy as np

from ..checks import is_loopback
from . import ring as R

__all__ = [
    "LiveHub",
    "main",
    "make_server",
    "WINDOW_S",
    "PUSH_PERIOD_S",
    "PLOT_RATE_HZ",
    "CLIENT_QUEUE",
    "CLIENT_TIMEOUT_S",
    "ERROR_LOG_PERIOD_S",
]

#: Seconds of history a new page gets (it shows the last 10 s).
WINDOW_S = 12.0
#: Period of the pushed updates [s] (25 Hz).
PUSH_PERIOD_S = 0.04
#: Plotted samples per second (the ring holds every tick; collisions use every tick).
PLOT_RATE_HZ = 100.0
#: Updates queued per browser before it counts as stalled and is disconnected.
CLIENT_QUEUE = 64
#: A browser's socket timeout [s]: a write (or a request) blocked this long drops it.
CLIENT_TIMEOUT_S = 5.0
#: The shortest time between two error lines of the push thread on stderr [s].
ERROR_LOG_PERIOD_S = 10.0
#: Host names a page served on a loopback address answers to (with its port).
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
#: The largest request body read [bytes].
MAX_BODY = 4096

_STATIC = {
    "index.html": "text/html; charset=utf-8",
    "live.js": "text/javascript; charset=utf-8",
    "live.css": "text/css; charset=utf-8",
    "uPlot.iife.min.js": "text/javascript; charset=utf-8",
    "uPlot.min.css": "text/css; charset=utf-8",
    "uPlot.LICENSE": "text/plain; charset=utf-8",
}
_SERIES = ("t", "Fm", "Fc", "Ft", "vd", "va", "pen", "E", "Ea")


def _f(x, digits: int = 6):
    return R.finite_or_none(x, digits)


def _fl(a, digits: int = 6) -> list:
    return [_f(v, digits) for v in a]


class LiveHub:
    """The web process's state: ring reader, collision tracking, history and subscribers.

    Parameters
    ----------
    ring : TelemetryRing
        Attached.
    scenario : spacehil.config.Scenario
    mode : {"hil", "emulate"}
    truth : bool
        Simulate the ground truth (in a thread) for the collision table.
    """

    def __init__(self, ring: R.TelemetryRing, scenario, mode: str = "hil", truth: bool = True):
        from ..metrics import CollisionTracker
        from ..tracking import initial_speed

        self.ring = ring
        self.sc = scenario
        self.mode = mode
        self.v0 = initial_speed(scenario)
        v = np.asarray(scenario.initial.relative_velocity_mps, dtype=np.float64)
        nv = float(np.linalg.norm(v))
        self.normal = v / nv if nv > 0 else np.array([1.0, 0.0, 0.0])
        self.tracker = CollisionTracker(scenario.detection.force_off_N, self.v0)
        self.force_on = scenario.detection.force_on_N
        self.force_off = scenario.detection.force_off_N
        self._gate = False
        dt = scenario.sample_time_s if mode == "hil" else 0.005
        self.decimate = max(1, int(round(1.0 / (PLOT_RATE_HZ * dt))))
        self._row = 0  # rows seen
        self._hist = collections.deque(maxlen=int(WINDOW_S * PLOT_RATE_HZ) + 64)
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self.messages = 0
        self.errors = 0  # failed polls/broadcasts (logged to stderr, rate-limited)
        self.stop_requests = 0  # POST /stop accepted (each one written to stderr)
        self.k_last = math.nan
        self.c_last = math.nan
        self.truth_coll: list[dict] | None = None
        self.truth_state = "off" if not truth else "computing"
        self.closed = threading.Event()
        self.status: dict = {}
        self._collisions: list = []
        self._ident: dict = {}
        self.status = self._status()  # before the first poll too (``/api/state``)
        self._ident = self._identification()
        if truth:
            threading.Thread(target=self._truth, name="truth", daemon=True).start()

    # -- the ground truth -----------------------------------------------------------

    def _truth(self) -> None:
        try:
            from ..metrics import truth_collision_table
            from ..session import simulate_scenario_truth

            tr = simulate_scenario_truth(self.sc)
            self.truth_coll = truth_collision_table(tr.collisions, self.v0)
            self.truth_state = "ready"
        except Exception as exc:  # noqa: BLE001 - the page says so
            self.truth_state = f"failed: {type(exc).__name__}: {exc}"

    # -- one update -------------------------------------------------------------------

    def poll(self) -> bytes:
        """Read the ring's new rows, update everything; the encoded SSE update.

        Returns
        -------
        bytes
            ``data: {...}\\n\\n``.
        """
        rows = self.ring.read_new()
        fi = {n: i for i, n in enumerate(R.FIELDS)}
        n = self.normal
        upd = {k: [] for k in _SERIES}
        if rows.shape[0]:
            t = rows[:, fi["t_s"]]
            fm = rows[:, fi["mea_Fx_N"] : fi["mea_Fx_N"] + 3]
            fc = rows[:, fi["comp_Fx_N"] : fi["comp_Fx_N"] + 3]
            ft = rows[:, fi["true_Fx_N"] : fi["true_Fx_N"] + 3]
            vd = rows[:, fi["des_vx_mps"] : fi["des_vx_mps"] + 3]
            va = rows[:, fi["act_vx_mps"] : fi["act_vx_mps"] + 3]
            self._collide(rows, fi, t, fm, ft, vd, va, fc)
            k = rows[:, fi["k_hat_N_per_m"]]
            c = rows[:, fi["c_hat_Ns_per_m"]]
            fk = np.flatnonzero(np.isfinite(k))
            if fk.size:
                self.k_last = float(k[fk[-1]])
            fc_ = np.flatnonzero(np.isfinite(c))
            if fc_.size:
                self.c_last = float(c[fc_[-1]])
            # decimate by the global row index, so successive updates join evenly
            idx = np.arange(self._row, self._row + rows.shape[0])
            keep = np.flatnonzero(idx % self.decimate == 0)
            if rows.shape[0] and (self.ring.header[R.H_STATE] >= R.STATE_STOPPED):
                if keep.size == 0 or keep[-1] != rows.shape[0] - 1:
                    keep = np.append(keep, rows.shape[0] - 1)  # the last sample of the run
            self._row += rows.shape[0]
            cols = {
                "t": t[keep],
                "Fm": fm[keep] @ n,
                "Fc": fc[keep] @ n,
                "Ft": ft[keep] @ n,
                "vd": vd[keep] @ n,
                "va": va[keep] @ n,
                "pen": rows[keep, fi["penetration_m"]] * 1e3,
                "E": rows[keep, fi["E_port_J"]],
                "Ea": rows[keep, fi["E_port_act_J"]],
            }
            upd = {key: _fl(val) for key, val in cols.items()}
            with self._lock:
                for i in range(len(upd["t"])):
                    self._hist.append(tuple(upd[key][i] for key in _SERIES))
        self.status = self._status()
        self._collisions = self._table()
        self._ident = self._identification()
        msg = {"type": "update", **upd, "status": self.status, "collisions": self._collisions,
               "ident": self._ident}  # fmt: skip
        self.messages += 1
        return _sse(msg)

    def _collide(self, rows, fi, t, fm, ft, vd, va, fc) -> None:
        gate = rows[:, fi["in_contact"]]
        fmag = np.linalg.norm(fm, axis=1)
        if not np.all(np.isfinite(gate)):  # the emulator: no controller gate; the same hysteresis
            gate = np.empty(rows.shape[0])
            g = self._gate
            for i, f in enumerate(fmag):
                g = f >= self.force_on if not g else not (f < self.force_off)
                gate[i] = g
            self._gate = g
        speed = np.linalg.norm(vd, axis=1)
        if not np.all(np.isfinite(speed)):
            speed = np.linalg.norm(va, axis=1)
        ftm = np.linalg.norm(ft, axis=1)
        ftrue = ftm if np.all(np.isfinite(ftm)) else None
        k = rows[:, fi["k_hat_N_per_m"]]
        c = rows[:, fi["c_hat_Ns_per_m"]]
        upd = rows[:, fi["id_updated"]]
        has_id = bool(np.all(np.isfinite(k)))
        # the rebound once the rendered wrench has ended (spacehil.metrics); the ring
        # carries its force only (an emulator's NaN: never, the closing tick's speed)
        self.tracker.update(
            t, np.nan_to_num(gate), np.nan_to_num(fmag), np.nan_to_num(speed), ftrue,
            k if has_id else None, c if has_id else None, np.nan_to_num(upd),
            wrench_zero=np.all(fc == 0.0, axis=1),
        )  # fmt: skip

    def _table(self) -> list[dict]:
        from ..metrics import collision_table

        rend = self.tracker.records()
        rows = collision_table(rend, self.truth_coll or [])[: len(rend)]
        out = []
        for r in rows:
            out.append(
                {
                    "n": r["n"],
                    "t": _f(r["t_start_s"], 5),
                    "cov": _f(r["cov"], 4),
                    "cof": _f(r["cof"], 4),
                    "peak": _f(r["peak_force_N"], 5),
                    "truth_cov": _f(r["truth_cov"], 4) if self.truth_coll is not None else None,
                    "dcov": _f(r["cov_error"], 3) if self.truth_coll is not None else None,
                }
            )
        return out

    def _identification(self) -> dict:
        recs = self.tracker.records()
        ks = np.array([r.get("k_hat_N_per_m", math.nan) for r in recs], dtype=np.float64)
        cs = np.array([r.get("c_hat_Ns_per_m", math.nan) for r in recs], dtype=np.float64)
        ks, cs = ks[np.isfinite(ks)], cs[np.isfinite(cs)]
        if self.tracker.n_updates == 0:  # the identifier's prior, never identified
            ks, cs = ks[:0], cs[:0]
        ct = self.sc.contact
        upd = self.tracker.n_updates > 0  # before the identifier's first update: its prior
        return {
            "updates": int(self.tracker.n_updates),
            "k": _f(self.k_last, 5) if upd else None,
            "c": _f(self.c_last, 5) if upd else None,
            "n": int(ks.size),
            "k_mean": _f(ks.mean(), 5) if ks.size else None,
            "k_std": _f(ks.std(), 3) if ks.size > 1 else None,
            "c_mean": _f(cs.mean(), 5) if cs.size else None,
            "c_std": _f(cs.std(), 3) if cs.size > 1 else None,
            "k_ref": _f(getattr(ct, "stiffness_N_per_m", math.nan), 5),
            "c_ref": _f(getattr(ct, "damping_Ns_per_m", math.nan), 5),
        }

    def _status(self) -> dict:
        from ..rt.monitor import reason_message, reason_name

        h = self.ring.header
        state = int(h[R.H_STATE])
        code = int(h[R.H_CODE])
        last = int(h[R.H_LAST_NS])
        age = (time.perf_counter_ns() - last) * 1e-9 if last else None
        return {
            "mode": self.mode,
            "scenario": self.sc.name,
            "strategy": self.sc.strategy if self.mode == "hil" else "(emulated rig)",
            "state": R.STATE_NAMES.get(state, str(state)),
            "code": reason_name(code) if code else None,
            "reason": reason_message(code) if code else None,
            "stop_requested": bool(h[R.H_STOP_REQ]),
            "cycles": int(h[R.H_CYCLES]),
            "ticks": int(h[R.H_TICKS]),
            "late": int(h[R.H_LATE]),
            "missed": int(h[R.H_MISSED]),
            "deadline_misses": int(h[R.H_DEADLINE]),
            "sensor_gaps": int(h[R.H_SENSOR_GAPS]),
            "stale_robot": int(h[R.H_STALE_ROBOT]),
            "sensor_faults": int(h[R.H_SENSOR_FAULTS]),
            "rail_faults": int(h[R.H_RAIL_FAULTS]),
            "read_timeouts": int(h[R.H_READ_TIMEOUTS]),
            "latency_us": _f(h[R.H_LAT_LAST_NS] * 1e-3, 4),
            "latency_max_us": _f(h[R.H_LAT_MAX_NS] * 1e-3, 4),
            "last_sample_age_s": _f(age, 3) if age is not None else None,
            "samples": int(h[R.H_SEQ]),
            "truth": self.truth_state,
            "normal": _fl(self.normal, 4),
            "clients": len(self._clients),
        }

    # -- subscribers ------------------------------------------------------------------

    def snapshot(self) -> bytes:
        """The encoded SSE snapshot: the history, status, table, identification.

        Returns
        -------
        bytes
        """
        with self._lock:
            return self._snapshot()

    def _snapshot(self) -> bytes:
        hist = list(self._hist)
        cols = list(zip(*hist, strict=True)) if hist else [[] for _ in _SERIES]
        msg = {"type": "snapshot", **{k: list(v) for k, v in zip(_SERIES, cols, strict=True)}}
        msg.update(status=self.status, collisions=self._collisions, ident=self._ident)
        return _sse(msg)

    def subscribe(self) -> _Client:
        """A new browser's queue, the snapshot first.

        Returns
        -------
        _Client
        """
        c = _Client()
        with self._lock:
            c.q.put_nowait(self._snapshot())
            self._clients.append(c)
        return c

    def unsubscribe(self, c: _Client) -> None:
        """Forget a browser.

        Parameters
        ----------
        c : _Client
        """
        with self._lock:
            if c in self._clients:
                self._clients.remove(c)

    def broadcast(self, msg: bytes) -> None:
        """Queue an update for every browser; one whose queue is full is marked stalled.

        Parameters
        ----------
        msg : bytes
        """
        with self._lock:
            for c in self._clients:
                try:
                    c.q.put_nowait(msg)
                except queue.Full:
                    c.stalled = True

    def run(self) -> None:
        """Poll the ring and broadcast every :data:`PUSH_PERIOD_S` until closed.

        An exception in a poll or broadcast is counted (:attr:`errors`),
        written to stderr (the first, then at most one line every
        :data:`ERROR_LOG_PERIOD_S`, with the count) and the loop goes on.
        """
        nxt = time.monotonic()
        t_log, n_logged = -math.inf, 0
        while not self.closed.is_set():
            try:
                self.broadcast(self.poll())
            except Exception as exc:  # noqa: BLE001 - the page must not freeze for good
                self.errors += 1
                now = time.monotonic()
                if now - t_log >= ERROR_LOG_PERIOD_S:
                    more = self.errors - n_logged - 1
                    print(
                        f"update failed ({self.errors} so far"
                        f"{f', {more} not shown' if more else ''}): {type(exc).__name__}: {exc}",
                        file=sys.stderr,
                        flush=True,
                    )
                    t_log, n_logged = now, self.errors
            nxt += PUSH_PERIOD_S
            delay = nxt - time.monotonic()
            if delay < -1.0:
                nxt = time.monotonic()
            self.closed.wait(max(delay, 0.0))


class _Client:
    def __init__(self):
        self.q: queue.Queue = queue.Queue(maxsize=CLIENT_QUEUE)
        self.stalled = False


def _sse(msg: dict) -> bytes:
    return b"data: " + json.dumps(msg, separators=(",", ":")).encode() + b"\n\n"


class _Handler(BaseHTTPRequestHandler):
    hub: LiveHub  # set on the class made per server
    server_version = "spacehil-live"
    # the connection's socket timeout: a browser that stops reading blocks a write at most
    # this long, then the write raises and the connection is dropped (StreamRequestHandler)
    timeout = CLIENT_TIMEOUT_S

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, obj, code: int = 200) -> None:
        self._send(code, json.dumps(obj).encode(), "application/json")

    def _host_refused(self) -> bool:
        """403 unless, on a loopback address, ``Host`` is a loopback name with our port."""
        bound, port = self.server.server_address[:2]
        if not is_loopback(bound):
            return False  # served to a network on purpose (the CLI warns): any name
        host = (self.headers.get("Host") or "").strip().lower()
        names = {*LOOPBACK_NAMES, bound, self.server.given_host.lower()}
        if host in {f"{n}:{port}" for n in names}:
            return False
        self._send(403, b"not a loopback host name\n", "text/plain")
        return True

    def do_GET(self):  # noqa: N802 - the base class's name
        if self._host_refused():
            return
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            return self._static("index.html")
        if path.startswith("/static/"):
            return self._static(path[len("/static/") :])
        if path == "/events":
            return self._events()
        if path == "/api/state":
            h = self.hub
            return self._json(
                {"status": h.status, "collisions": h._collisions, "ident": h._ident,
                 "messages": h.messages, "errors": h.errors, "pid": os.getpid()}
            )  # fmt: skip
        self._send(404, b"not found\n", "text/plain")

    def do_POST(self):  # noqa: N802
        if self._host_refused():
            return
        path = self.path.split("?", 1)[0]
        try:
            n = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            n = -1
        if n < 0:
            self.close_connection = True
            return self._send(400, b"Content-Length is not a length\n", "text/plain")
        if n > MAX_BODY:
            self.close_connection = True
            return self._send(413, b"a body of at most 4096 bytes\n", "text/plain")
        if n:
            self.rfile.read(n)
        if path != "/stop":
            return self._send(404, b"not found\n", "text/plain")
        origin = self.headers.get("Origin")
        ctype = (self.headers.get("Content-Type") or "").split(";", 1)[0].strip().lower()
        if ctype != "application/json" or (
            origin is not None
            and origin.split("//", 1)[-1].lower() != self.headers.get("Host", "").lower()
        ):
            return self._send(
                403, b"POST /stop takes application/json from the page's own origin\n",
                "text/plain",
            )  # fmt: skip
        self.hub.ring.request_stop()
        self.hub.stop_requests += 1
        print(
            f"spacehil live: stop requested from {self.client_address[0]} "
            f"(request {self.hub.stop_requests})",
            file=sys.stderr,
            flush=True,
        )
        return self._json({"stop_requested": True})

    def do_PUT(self):  # noqa: N802
        self._send(405, b"the page can only stop a run (POST /stop)\n", "text/plain")

    do_DELETE = do_PATCH = do_PUT

    def _static(self, name: str) -> None:
        ctype = _STATIC.get(name)
        if ctype is None:
            return self._send(404, b"not found\n", "text/plain")
        body = (resources.files("spacehil.live") / "static" / name).read_bytes()
        self._send(200, body, ctype)

    def _events(self) -> None:
        hub = self.hub
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Accel-Buffering", "no")
        self.end_headers()
        c = hub.subscribe()
        try:
            self.wfile.write(b"retry: 500\n\n")
            while not hub.closed.is_set() and not c.stalled:
                try:
                    msg = c.q.get(timeout=1.0)
                except queue.Empty:
                    msg = b": ping\n\n"
                self.wfile.write(msg)
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            hub.unsubscribe(c)
            self.close_connection = True


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    given_host = "127.0.0.1"  #: the name the page was asked to serve on (``--host``)

    def handle_error(self, request, client_address):
        """A client that hung up is not an error; anything else: one line, not a traceback."""
        exc = sys.exc_info()[1]
        if isinstance(exc, ConnectionError | TimeoutError):
            return
        print(f"spacehil live: request from {client_address[0]}: {exc!r}", file=sys.stderr)


def _parent_alive(pid: int) -> bool:
    if pid <= 0:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def make_server(hub: LiveHub, host: str = "127.0.0.1", port: int = 0) -> ThreadingHTTPServer:
    """The page's HTTP server for ``hub`` (a thread per connection), bound, not yet serving.

    Parameters
    ----------
    hub : LiveHub
    host : str
        Address to bind.
    port : int
        Port (0: any free one; ``server_address`` says which).

    Returns
    -------
    http.server.ThreadingHTTPServer
        Call ``serve_forever`` (and :meth:`LiveHub.run` for the updates).

    Raises
    ------
    OSError
        When the address cannot be bound.
    """
    handler = type("Handler", (_Handler,), {"hub": hub})
    httpd = _Server((host, port), handler)
    httpd.given_host = host
    return httpd


def _leave_realtime_policy() -> None:
    """Drop a real-time scheduling policy inherited from the runner (nice then works)."""
    if not hasattr(os, "sched_getscheduler"):
        return
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass


def main(argv: list[str] | None = None) -> int:
    """Run the web process (``python -m spacehil.live.server``).

    Parameters
    ----------
    argv : list of str, optional
        ``--ring PATH --scenario JSON [--host H] [--port P] [--mode hil|emulate]
        [--parent PID] [--no-truth] [--avoid-cpu N]``.

    Returns
    -------
    int
        The exit status (2: the port cannot be bound).
    """
    ap = argparse.ArgumentParser(prog="spacehil.live.server", description=__doc__.split("\n")[0])
    ap.add_argument("--ring", required=True)
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8050)
    ap.add_argument("--mode", default="hil", choices=("hil", "emulate"))
    ap.add_argument("--parent", type=int, default=0)
    ap.add_argument("--no-truth", action="store_true")
    ap.add_argument("--avoid-cpu", type=int, default=-1)
    a = ap.parse_args(argv)
    _leave_realtime_policy()
    try:
        os.nice(10)
    except OSError:
        pass
    if a.avoid_cpu >= 0 and hasattr(os, "sched_setaffinity"):
        rest = os.sched_getaffinity(0) - {a.avoid_cpu}
        if rest:  # off the loop's CPU: its caches stay the loop's while it sleeps
            os.sched_setaffinity(0, rest)
    from ..config import Scenario

    with open(a.scenario, encoding="utf-8") as fh:
        sc = Scenario.model_validate_json(fh.read())
    ring = R.TelemetryRing(a.ring)
    hub = LiveHub(ring, sc, a.mode, truth=not a.no_truth)
    try:
        httpd = make_server(hub, a.host, a.port)
    except OSError as exc:
        print(f"cannot serve on {a.host}:{a.port}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    ring.header[R.H_WEB_PID] = os.getpid()
    ring.header[R.H_WEB_PORT] = httpd.server_address[1]

    def _term(signum, frame):
        hub.closed.set()

    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the runner's (its safe stop)
    threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.2},
                     daemon=True).start()  # fmt: skip
    pusher = threading.Thread(target=hub.run, name="push", daemon=True)
    pusher.start()
    orphan = False
    while not hub.closed.wait(0.5):
        if not _parent_alive(a.parent):
            orphan = True
            break
    hub.closed.set()
    if orphan:  # the runner was killed: nobody else removes its files
        for f in (a.ring, a.scenario):
            try:
                os.unlink(f)
            except OSError:
                pass
    pusher.join(timeout=2.0)
    httpd.shutdown()
    httpd.server_close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
