"""The rig as one driver: the KUKA RSI link (robot-paced) and the Net F/T stream beside it.

:class:`RigDriver` is what the real-time runner talks to: its
:meth:`~RigDriver.read` blocks on the robot's next RSI packet, then copies
the F/T sensor's sample of the packet's tick (never waiting for it: the
latest, or, when this side read late and newer records came in meanwhile,
the one paired with the packet, :meth:`RigDriver._pair`; the samples of the
ticks before it are :meth:`RigDriver.fill_sensor_history`'s), so one call fills the
whole :data:`~spacehil.boundary.Measurement`: joints and rail,
``robot_age``, wrench, ``sensor_age`` and the status bits ``ROBOT_VALID |
SENSOR_VALID`` (never ``RATES_VALID``: RSI reports no rates).
:meth:`~RigDriver.write` answers the RSI packet.
"""

from __future__ import annotations

from .ati_netft import RDT_PORT, NetFtDriver
from .base import ROBOT_PACED
from .kuka_rsi import RSI_DEFAULT_PORT, RsiDriver
from .net import LOOPBACK, format_address, parse_address

__all__ = ["RigDriver", "make_driver"]

#: Packets over which the sensor-to-robot pairing is the smallest lead (1 s at 4 ms).
_PAIR_WINDOW = 250
#: A lead over the pairing of more than this many cycles is a jump of the stream, not a late read.
_PAIR_MAX_CYCLES = 2


class RigDriver:
    """A KUKA RSI driver and an ATI Net F/T driver as one robot-paced Driver.

    Parameters
    ----------
    rsi : RsiDriver
        The robot link (it owns the clock).
    netft : NetFtDriver
        The wrench channel.

    Attributes
    ----------
    pacing : str
        ``"robot"``.
    cycle_s : float
        The RSI cycle [s].
    rsi : RsiDriver
    netft : NetFtDriver
    """

    pacing = ROBOT_PACED

    def __init__(self, rsi: RsiDriver, netft: NetFtDriver):
        self.rsi = rsi
        self.netft = netft
        self.cycle_s = rsi.cycle_s
        self._leads = [0] * _PAIR_WINDOW
        self._n_leads = 0
        self._back = 0

    def open(self) -> None:
        """Open the sensor stream first (a dead sensor fails before the robot link), then RSI."""
        self.netft.open()
        try:
            self.rsi.open()
        except BaseException:
            self.netft.close()
            raise

    def read(self, meas, timeout_s: float) -> bool:
        """Wait for the robot's packet, then take the sensor's latest sample.

        Parameters
        ----------
        meas : numpy.void
            ``Measurement().arr[0]``, filled in place.
        timeout_s : float
            Longest wait for the robot [s].

        Returns
        -------
        bool
            True if a fresh robot packet came (the sensor's freshness is its
            ``SENSOR_VALID`` bit).
        """
        ok = self.rsi.read(meas, timeout_s)
        self.netft.fill(meas)
        self._back = 0
        if ok:
            self._pair(meas)
        return ok

    def _pair(self, meas) -> None:
        """The sensor sample of the packet's tick: the newest that arrived with the packet.

        The sensor's records and the robot's ticks are two clocks; how many
        records the newest one leads the packet's tick by grows when this side
        reads late (records of later samples came in meanwhile). The smallest
        lead over the last :data:`_PAIR_WINDOW` packets is the pairing (a
        slow drift of the clocks is followed); a newer record than that is
        not the packet's tick's: the record of the pairing is used instead.
        A lead more than :data:`_PAIR_MAX_CYCLES` cycles over it is a jump of
        the stream (restarted, or back after a silence): the pairing starts
        again from that packet.
        """
        newest = self.netft.newest_sequence
        if newest is None:
            return
        per_tick = self.netft.tick_s * self.netft.rate_hz
        lead = newest - round(int(meas["tick"]) * per_tick)
        self._leads[self._n_leads % _PAIR_WINDOW] = lead
        self._n_leads += 1
        if self._n_leads < _PAIR_WINDOW:
            low = min(self._leads[: self._n_leads])
        else:
            low = min(self._leads)
        back = lead - low
        if back > _PAIR_MAX_CYCLES * self.cycle_s * self.netft.rate_hz:
            # not a late read: the stream restarted, stalled or jumped; pair anew from here
            self._leads[0] = lead
            self._n_leads = 1
            back = 0
        if back > 0 and self.netft.fill_back(meas, back):
            self._back = back

    def fill_sensor_history(self, wrench, ages) -> int:
        """The sensor's samples of the ticks before the latest (:meth:`NetFtDriver.fill_history`).

        Parameters
        ----------
        wrench : (n, 6) ndarray
            Row ``b``: the wrench ``b + 1`` ticks before the latest sample (written).
        ages : (n,) integer ndarray
            Their ages [ticks] (written).

        Returns
        -------
        int
            Rows filled.
        """
        return self.netft.fill_history(wrench, ages, self._back)

    def write(self, cmd) -> None:
        """Answer the robot's packet with a Command record element.

        Parameters
        ----------
        cmd : numpy.void
            ``Command().arr[0]``.
        """
        self.rsi.write(cmd)

    def close(self) -> None:
        """Close the robot link (a stop is sent first if it is live), then the sensor stream."""
        try:
            self.rsi.close()
        finally:
            self.netft.close()

    def counters(self) -> dict:
        """Both drivers' counters, prefixed ``rsi_`` and ``netft_``.

        Returns
        -------
        dict
        """
        out = {f"rsi_{k}": v for k, v in self.rsi.counters().items()}
        out.update({f"netft_{k}": v for k, v in self.netft.counters().items()})
        return out

    def __repr__(self) -> str:
        return f"RigDriver({self.rsi!r}, {self.netft!r})"


def make_driver(
    scenario,
    rsi_bind=None,
    netft=None,
    *,
    netft_bind=None,
    calibration=None,
    open_timeout_s: float = 0.5,
    bias_on_open: bool = False,
    **rsi_options,
) -> RigDriver:
    """The rig's driver for a scenario (what :func:`spacehil.rt.runner.rig_driver` calls).

    Parameters
    ----------
    scenario : spacehil.config.Scenario
        Its ``sample_time_s`` is the unit of the ages and of ``Measurement.tick``;
        its ``robot.command_period_s`` (if set) the RSI cycle, unless
        ``cycle_s`` is given.
    rsi_bind : str or tuple, optional
        ``HOST:PORT`` the RSI driver listens on (default ``127.0.0.1:59152``).
    netft : str or tuple, optional
        The Net F/T's ``HOST:PORT`` (default ``127.0.0.1:49152``).
    netft_bind : str or tuple, optional
        Local ``HOST:PORT`` of the Net F/T client (default: a free port on the
        interface the route to the sensor takes; ``127.0.0.1`` on loopback).
    calibration : NetFtCalibration, str or pathlib.Path, optional
        Counts per unit, or a ``netftapi2.xml``.
    open_timeout_s : float
        How long the sensor may take to send its first record.
    bias_on_open : bool
        Bias the sensor once streaming.
    **rsi_options
        Fields of :class:`~spacehil.hw.kuka_rsi.RsiConfig` (``peer``,
        ``correction``, ``timeout_cycles``, ``cycle_s``, ...).

    Returns
    -------
    RigDriver
    """
    dt = float(scenario.sample_time_s)
    if "cycle_s" not in rsi_options:
        cp = getattr(scenario.robot, "command_period_s", None)
        rsi_options["cycle_s"] = 0.004 if cp is None else float(cp)
    rsi_options.setdefault("tick_s", dt)
    rsi_addr = parse_address(rsi_bind) if rsi_bind else (LOOPBACK, RSI_DEFAULT_PORT)
    ft_addr = parse_address(netft) if netft else (LOOPBACK, RDT_PORT)
    rsi = RsiDriver(bind=format_address(rsi_addr), **rsi_options)
    ft = NetFtDriver(
        sensor=ft_addr,
        bind=netft_bind,
        calibration=calibration,
        open_timeout_s=open_timeout_s,
        tick_s=dt,
        cycle_s=rsi.cycle_s,
        bias_on_open=bias_on_open,
    )
    return RigDriver(rsi, ft)
