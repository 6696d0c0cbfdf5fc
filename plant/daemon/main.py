"""``plant`` command line: load the config, bind the plant link, serve until SIGINT/SIGTERM.

Start-up, validation, logging and exit codes are the shared daemon skeleton's (geoadapt/daemon_main.py):
0 after SIGINT/SIGTERM (a final ``stats {...}`` line is logged); 2 for a bad configuration or command line
(one line naming the key, nothing is bound) or when the plant port cannot be bound (the message names
host:port); 1 for an unexpected internal error.

Log lines go to stderr with time and level: the start-up line (endpoints, instance, sysid, mode, speed
factor, rate), then one line per state change (locked to fcu, launch clamp released, stall, fcu lost,
re-locked, payload event).
"""

from __future__ import annotations

import argparse
import ctypes
import socket
import sys
import time

from geoadapt.config import ConfigError
from geoadapt.daemon_main import DaemonSpec
from geoadapt.daemon_main import build_parser as _build_parser
from geoadapt.daemon_main import main as _main
from geoadapt.realtime import RealtimeRefused
from geoadapt.startup import StartupError, fcu_address_host, port_of, resolve_host

__all__ = ["main", "build_parser", "parse_fcu_address"]

EXAMPLE = """\
example:
  plant --config configs/scenarios/seed_lissajous.toml --variant adaptive
  plant --config configs/scenarios/seed_lissajous.toml --instance 1 --set plant.speed_factor=1 --no-telemetry

The plant binds UDP link.host:(link.plant_port_base + N) (default 127.0.0.1:4560+N), waits for the fcu's
PX4 HEARTBEAT, then serves ODOMETRY / takes HIL_ACTUATOR_CONTROLS (see plant/daemon/server.py for the
protocol). Every key: docs/configuration.md.
"""


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("geoadapt")
    except Exception:  # noqa: BLE001 - running from a source tree without metadata
        return "unknown"


def parse_fcu_address(text: str, family: int) -> tuple | None:
    """``plant.fcu_address``: None for "auto", else a numeric socket address for "host:port"
    (``[v6]:port`` for IPv6). ConfigError naming the key if it does not parse or resolve."""
    host = fcu_address_host(text)  # the shared start-up check already refused a bad one
    if host is None:
        return None
    port = int(text.rpartition(":")[2])
    try:
        infos = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    except OSError as e:
        raise ConfigError("plant.fcu_address", f"cannot resolve {host!r}: {e}") from None
    fam, _, _, _, addr = infos[0]
    return addr[:2] if fam == socket.AF_INET else addr


def _set_timer_slack() -> None:
    """1 ns timer slack: sleeps wake up to ~50 us earlier on Linux, whose default timer slack for
    a normal thread is 50 us (prctl(2), PR_SET_TIMERSLACK; docs/benchmarks.md measures the loop's timing). Best effort."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK
        except Exception:  # noqa: BLE001
            pass


def _serve(cfg, args, log, stop) -> int:
    host = cfg["link.host"]
    port = port_of(cfg, "link.plant_port_base", args.instance)
    family = resolve_host("link.host", host)
    fcu_addr = parse_fcu_address(cfg["plant.fcu_address"], family)
    from plant.core.plant import Plant

    try:
        plant = Plant.from_config(cfg)
    except (ValueError, KeyError) as e:
        raise ConfigError("", f"the plant cannot be built from it: {e}") from None
    plant.clamped = True  # launch clamp until the first armed command

    from geoadapt.udp import PortInUseError, UdpEndpoint

    from .server import PlantServer
    from .telemetry import make_telemetry

    try:
        ep = UdpEndpoint(host, port, track_peers=False, rcvbuf=1 << 20)
    except PortInUseError as e:
        raise StartupError(f"plant link: {e.strerror or e} (UDP {host}:{port})") from None
    except OSError as e:
        raise StartupError(f"plant link: cannot bind UDP {host}:{port}: {e.strerror or e}") from None

    telemetry = None
    server = None
    refused: RealtimeRefused | None = None
    code = 0
    try:
        telemetry = make_telemetry(
            bool(cfg["plant.telemetry.enabled"]) and not args.no_telemetry,
            args.instance, host, cfg["link.zenoh_port_base"], log.info,
        )
        server = PlantServer(cfg, args.instance, ep, plant, fcu_addr=fcu_addr, telemetry=telemetry, log=log.info)
        try:  # this thread runs the loop; the telemetry threads exist and stay fair-scheduled
            server.apply_realtime()
        except RealtimeRefused as e:
            server, refused = None, e  # nothing ran: no stats line; the error once everything is closed
            return code
        log.info(server.describe())
        _set_timer_slack()
        server.run(stop.is_set)
        log.info(f"{stop.signal_name}: shutting down at t={server.t_usec * 1e-6:.3f} s")
    except Exception as e:  # noqa: BLE001 - report, then clean up below
        log.exception(f"internal error: {e!r}")
        code = 1
    finally:
        t0 = time.monotonic()
        if telemetry is not None:
            try:
                telemetry.close()
            except Exception as e:  # noqa: BLE001
                log.info(f"telemetry close failed: {e!r}")
        ep.close()
        if server is not None:
            log.info(server.stats_line())
            if time.monotonic() - t0 > 1.0:
                log.info(f"shutdown took {time.monotonic() - t0:.1f} s")
        if refused is not None:
            raise ConfigError("plant.realtime", str(refused)) from None
    return code


SPEC = DaemonSpec(
    "plant",
    "geoadapt plant simulator: serves the quadrotor dynamics to the fcu over MAVLink 2 / UDP (lockstep or "
    "free-running) and publishes ground truth on Zenoh.",
    serve=_serve,
    epilog=EXAMPLE,
    version=f"plant (geoadapt) {_version()}",
)


def build_parser() -> argparse.ArgumentParser:
    return _build_parser(SPEC)


def main(argv: list[str] | None = None) -> int:
    return _main(SPEC, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
