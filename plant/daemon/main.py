"""``plant`` command line: load the config, bind the plant link, serve until SIGINT/SIGTERM.

Exit codes: 0 after SIGINT/SIGTERM (a final ``stats {...}`` line is logged); 2 for a bad configuration or
command line (the message names the key, nothing is bound) or when the plant port cannot be bound (the
message names host:port); 1 for an unexpected internal error.

Log lines go to stderr: the start-up line (endpoints, instance, sysid, mode, speed factor, rate), then one
line per state change (locked to fcu, launch clamp released, stall, fcu lost, re-locked, payload event).
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import signal
import socket
import sys
import time

from geoadapt.config import ConfigError, load_config

__all__ = ["main", "build_parser", "parse_fcu_address"]

EXAMPLE = """\
example:
  plant --config configs/scenarios/seed_lissajous.toml --variant adaptive
  plant --config configs/scenarios/seed_lissajous.toml --instance 1 --set plant.speed_factor=1 --no-telemetry

The plant binds UDP link.host:(link.plant_port_base + N) (default 127.0.0.1:4560+N), waits for the fcu's
PX4 HEARTBEAT, then serves ODOMETRY / takes HIL_ACTUATOR_CONTROLS (see plant/daemon/server.py for the
protocol). Every key: docs/configuration.md.
"""

MAX_INSTANCE = 249  # sysid 1 + N: the vehicle's id, which PX4 (and the fcu's MAV_SYS_ID) keeps in 1..250


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("geoadapt")
    except Exception:  # noqa: BLE001 - running from a source tree without metadata
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="plant",
        description="geoadapt plant simulator: serves the quadrotor dynamics to the fcu over MAVLink 2 / UDP "
        "(lockstep or free-running) and publishes ground truth on Zenoh.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", required=True, metavar="FILE", help="scenario or vehicle TOML file")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help=f"vehicle instance 0..{MAX_INSTANCE}: port 4560+N, sysid 1+N, zenoh prefix geoadapt/N (default 0)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a config key, e.g. --set plant.speed_factor=1 (repeatable)")
    p.add_argument("--variant", default=None, metavar="NAME", help="scenario variant (default: the first)")
    p.add_argument("--no-telemetry", action="store_true", help="do not open a Zenoh session")
    p.add_argument("--version", action="version", version=f"plant (geoadapt) {_version()}")
    return p


def parse_fcu_address(text: str, family: int) -> tuple | None:
    """``plant.fcu_address``: None for "auto", else a numeric socket address for "host:port"
    (``[v6]:port`` for IPv6). ConfigError naming the key if it does not parse or resolve."""
    if text == "auto":
        return None
    host, sep, port_text = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not sep or not host or not 0 < port < 65536:
        raise ConfigError("plant.fcu_address", f'expected "auto" or "host:port", got {text!r}')
    try:
        infos = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    except OSError as e:
        raise ConfigError("plant.fcu_address", f"cannot resolve {host!r}: {e}") from None
    fam, _, _, _, addr = infos[0]
    return addr[:2] if fam == socket.AF_INET else addr


def _set_timer_slack() -> None:
    """1 ns timer slack: sleeps wake ~50 us earlier on Linux (transport-facts.md section 4). Best effort."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK
        except Exception:  # noqa: BLE001
            pass


def _logger(instance: int) -> logging.Logger:
    log = logging.getLogger("plant")
    log.handlers.clear()
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter(f"%(asctime)s.%(msecs)03d plant[{instance}] %(message)s", "%H:%M:%S"))
    log.addHandler(h)
    log.setLevel(logging.INFO)
    log.propagate = False
    return log


def _fail(msg: str) -> int:
    print(f"plant: error: {msg}", file=sys.stderr, flush=True)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = {"flag": False, "signal": None}

    def on_signal(signum, frame):  # noqa: ARG001
        stop["flag"] = True
        stop["signal"] = signum

    # installed first, so a signal during start-up still ends in a clean exit 0
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = _serve(args, stop)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if argv is None:  # run as a program (not called from a test): skip finalisation, see process_exit
        from geoadapt.process_exit import hard_exit
        hard_exit(code)
    return code


def _serve(args: argparse.Namespace, stop: dict) -> int:
    if not 0 <= args.instance <= MAX_INSTANCE:
        return _fail(f"--instance: must be 0..{MAX_INSTANCE} (sysid 1+N must be a PX4 system id, 1..250), got {args.instance}")

    # ---- everything that can be wrong with the configuration fails here, before anything is bound
    try:
        cfg = load_config(args.config, args.overrides, args.variant)
    except ConfigError as e:
        return _fail(f"config: {e}")
    except OSError as e:
        return _fail(f"config: cannot read {args.config!r}: {e.strerror or e}")
    host = cfg["link.host"]
    port = cfg["link.plant_port_base"] + args.instance
    if port > 65535:
        return _fail(f"config: link.plant_port_base: {cfg['link.plant_port_base']} + instance {args.instance} = {port} > 65535")
    try:
        family = socket.getaddrinfo(host, port, 0, socket.SOCK_DGRAM, socket.IPPROTO_UDP)[0][0]
    except OSError as e:
        return _fail(f"config: link.host: cannot resolve {host!r}: {e}")
    try:
        fcu_addr = parse_fcu_address(cfg["plant.fcu_address"], family)
    except ConfigError as e:
        return _fail(f"config: {e}")
    from plant.core.plant import Plant

    try:
        plant = Plant.from_config(cfg)
    except (ValueError, KeyError) as e:
        return _fail(f"config: the plant cannot be built from it: {e}")
    plant.clamped = True  # launch clamp until the first armed command

    from geoadapt.udp import PortInUseError, UdpEndpoint

    from .server import PlantServer
    from .telemetry import make_telemetry

    log = _logger(args.instance)
    try:
        ep = UdpEndpoint(host, port, track_peers=False, rcvbuf=1 << 20)
    except PortInUseError as e:
        return _fail(f"plant link: {e.strerror or e} (UDP {host}:{port})")
    except OSError as e:
        return _fail(f"plant link: cannot bind UDP {host}:{port}: {e.strerror or e}")

    telemetry = None
    server = None
    code = 0
    try:
        telemetry = make_telemetry(
            bool(cfg["plant.telemetry.enabled"]) and not args.no_telemetry,
            args.instance, host, cfg["link.zenoh_port_base"], log.info,
        )
        server = PlantServer(cfg, args.instance, ep, plant, fcu_addr=fcu_addr, telemetry=telemetry, log=log.info)
        log.info(server.describe())
        _set_timer_slack()
        server.run(lambda: stop["flag"])
        name = signal.Signals(stop["signal"]).name if stop["signal"] else "stop"
        log.info(f"{name}: shutting down at t={server.t_usec * 1e-6:.3f} s")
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
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
