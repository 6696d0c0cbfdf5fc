"""`fcu` command line: the fixed-rate adaptive geometric controller daemon.

Start-up, validation, logging and exit codes are the shared daemon skeleton's (geoadapt/daemon_main.py):
0 after SIGINT/SIGTERM, 2 for a bad command line or configuration or a port in use (one line on stderr),
1 for an internal error. Log lines go to stderr with time and level.
"""
from __future__ import annotations

import sys

from geoadapt.config import ConfigError
from geoadapt.daemon_main import DaemonSpec
from geoadapt.daemon_main import build_parser as _build_parser
from geoadapt.daemon_main import main as _main
from geoadapt.startup import StartupError

DESCRIPTION = ("Flight controller daemon: runs the adaptive geometric controller at fcu.rate_hz, talks MAVLink 2 over "
               "UDP to the plant (127.0.0.1:4560+N) and to ground tools the way PX4 does (sends to 14540+N for "
               "MAVSDK-style clients and 14550 for a GCS), and publishes Zenoh telemetry on tcp/127.0.0.1:7447+N. "
               "Example: fcu --config configs/scenarios/seed_lissajous.toml --instance 0")


def _check_config(cfg, args) -> None:
    from geoadapt.telemetry.session import parse_endpoints

    try:  # a typo here would otherwise only disable telemetry at run time
        parse_endpoints(cfg.get("fcu.telemetry.connect"))
    except ValueError as e:
        raise ConfigError("fcu.telemetry.connect", str(e)) from None


def _serve(cfg, args, log, stop) -> int:
    from geoadapt.mavlink_codec import SigningKeyError
    from geoadapt.realtime import RealtimeRefused
    from geoadapt.udp import PortInUseError

    from .app import FcuApp  # after config validation: a bad file fails fast and binds nothing

    def log_line(line: str, level: int = 20) -> None:  # 20 = logging.INFO
        log.log(level, line)

    try:
        app = FcuApp(cfg, args.instance, log=log_line, telemetry=not args.no_telemetry)
    except PortInUseError as e:
        raise StartupError(str(e)) from None
    except SigningKeyError as e:
        raise ConfigError("fcu.gcs.signing_key_file", str(e)) from None
    stop.on_set(lambda: setattr(app, "running", False))
    try:
        app.run()
    except RealtimeRefused as e:
        raise ConfigError("fcu.realtime", str(e)) from None
    finally:
        app.close()
    return 0


SPEC = DaemonSpec("fcu", DESCRIPTION, serve=_serve, check_config=_check_config)


def build_parser():
    return _build_parser(SPEC)


def main(argv=None) -> int:
    return _main(SPEC, argv)


if __name__ == "__main__":
    sys.exit(main())
