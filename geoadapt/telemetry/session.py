"""Zenoh session configurations for the daemons and the tools, and small session helpers.

Routing (verified by tests/test_telemetry_session.py with three processes): the fcu's session is a
**router** listening on ``tcp/<host>:<port_base + N>``; the plant's session is a **peer** that connects to
it (a peer may start first: it retries every 100-200 ms); tools are **clients** that connect to the same
endpoint. The router forwards plant -> tool and fcu -> tool. (A tool in peer mode does NOT receive the
plant's keys through the router, measured on eclipse-zenoh 1.10.2 with gossip off, hence clients.)
A client cannot open before its router exists (open raises), so :func:`open_session` retries.

Every config: multicast and gossip scouting off, ``scouting/delay: 0`` (open never waits 500 ms),
explicit endpoints only (the default would listen on ``tcp/[::]:0``, every interface), lease 1000 ms
(a hung peer is noticed in ~1 s), connect retry 100 -> 200 ms. See docs/transport-facts.md section 1.4.

For daemons and tools on different hosts run a standalone router (``zenohd -c configs/zenoh/router.json5``)
and pass ``router="tcp/<host>:7447"`` to both builders: the daemons become peers of it, tools clients.

Always close sessions (``with zenoh.open(cfg) as s`` or try/finally): an open one hangs process exit.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import zenoh

from geoadapt.telemetry.keys import DAEMONS, liveliness_key

DEFAULT_PORT_BASE = 7447
LEASE_MS = 1000
RETRY = {"period_init_ms": 100, "period_max_ms": 200, "period_increase_factor": 1.5}

_COMMON: dict[str, Any] = {
    "scouting": {"delay": 0, "multicast": {"enabled": False}, "gossip": {"enabled": False}},
    "transport": {"link": {"tx": {"lease": LEASE_MS}}},
}


def telemetry_endpoint(instance: int = 0, port_base: int = DEFAULT_PORT_BASE, host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port_base + instance>``: the fcu's router endpoint for instance N."""
    if isinstance(instance, bool) or not isinstance(instance, int) or instance < 0:
        raise ValueError(f"instance must be an integer >= 0, got {instance!r}")
    port = int(port_base) + instance
    if not 0 < port < 65536:
        raise ValueError(f"telemetry port {port} (port_base {port_base} + instance {instance}) is out of range")
    if not host or any(c in host for c in "/ "):
        raise ValueError(f"bad host {host!r}")
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"  # IPv6 literal
    return f"tcp/{host}:{port}"


def daemon_config_dict(
    instance: int,
    role: str,
    port_base: int = DEFAULT_PORT_BASE,
    host: str = "127.0.0.1",
    *,
    router: str | None = None,
) -> dict[str, Any]:
    """The JSON5 document behind :func:`daemon_config` (useful for printing and tests)."""
    if role not in DAEMONS:
        raise ValueError(f"role must be one of {DAEMONS}, got {role!r}")
    endpoint = telemetry_endpoint(instance, port_base, host)
    cfg = json.loads(json.dumps(_COMMON))
    if router is not None:
        # Standalone zenohd: both daemons are peers of it, listening nowhere.
        cfg.update(mode="peer", listen={"endpoints": []}, connect={"endpoints": [router], "retry": dict(RETRY)})
    elif role == "fcu":
        cfg.update(mode="router", listen={"endpoints": [endpoint]}, connect={"endpoints": []})
    else:
        cfg.update(mode="peer", listen={"endpoints": []}, connect={"endpoints": [endpoint], "retry": dict(RETRY)})
    return cfg


def daemon_config(
    instance: int,
    role: str,
    port_base: int = DEFAULT_PORT_BASE,
    host: str = "127.0.0.1",
    *,
    router: str | None = None,
) -> zenoh.Config:
    """Config for a daemon's session. ``role`` "fcu": router listening on ``tcp/host:port_base+N``;
    "plant": peer connecting there. With ``router="tcp/h:p"`` both connect to that standalone router instead."""
    return zenoh.Config.from_json5(json.dumps(daemon_config_dict(instance, role, port_base, host, router=router)))


def tool_config_dict(
    instance: int = 0,
    port_base: int = DEFAULT_PORT_BASE,
    host: str = "127.0.0.1",
    *,
    router: str | None = None,
) -> dict[str, Any]:
    endpoint = router if router is not None else telemetry_endpoint(instance, port_base, host)
    cfg = json.loads(json.dumps(_COMMON))
    cfg.update(mode="client", listen={"endpoints": []}, connect={"endpoints": [endpoint], "retry": dict(RETRY)})
    return cfg


def tool_config(
    instance: int = 0,
    port_base: int = DEFAULT_PORT_BASE,
    host: str = "127.0.0.1",
    *,
    router: str | None = None,
) -> zenoh.Config:
    """Config for a tool: client, connect-only, to the fcu's router of instance N (or to ``router``)."""
    return zenoh.Config.from_json5(json.dumps(tool_config_dict(instance, port_base, host, router=router)))


def open_session(
    config: zenoh.Config | dict[str, Any],
    *,
    timeout: float | None = None,
    stop_event: threading.Event | None = None,
    retry_period: float = 0.1,
) -> zenoh.Session | None:
    """Open a session, retrying while the router is not up yet (a client's open raises until it is).

    Returns the session, or None if ``stop_event`` was set or ``timeout`` (seconds) elapsed first.
    The caller owns the session and must close it.
    """
    deadline = None if timeout is None else time.monotonic() + timeout
    cfg = zenoh.Config.from_json5(json.dumps(config)) if isinstance(config, dict) else config
    while True:
        try:
            return zenoh.open(cfg)  # the Config object stays usable after a failed open (measured)
        except zenoh.ZError:  # "Unable to connect to any of [...]": the router is not up yet
            pass
        if stop_event is not None and stop_event.is_set():
            return None
        if deadline is not None and time.monotonic() >= deadline:
            return None
        wait = retry_period if deadline is None else max(0.0, min(retry_period, deadline - time.monotonic()))
        if stop_event is not None:
            if stop_event.wait(wait):
                return None
        else:
            time.sleep(wait)


def declare_liveliness_token(session: zenoh.Session, instance: int, role: str) -> Any:
    """Declare ``geoadapt/<N>/alive/<role>``; tools watch it with
    ``session.liveliness().declare_subscriber("geoadapt/<N>/alive/*", cb, history=True)``.
    Keep the returned token referenced: dropping it undeclares it. It also disappears when the session closes
    (or ~1 s after the process hangs, lease 1000 ms)."""
    return session.liveliness().declare_token(liveliness_key(instance, role))


def add_connection_arguments(parser: Any) -> None:
    """Adds ``--instance``, ``--port-base``, ``--host``, ``--router`` to an argparse parser (tools)."""
    parser.add_argument("--instance", type=int, default=0, help="vehicle instance N (key prefix geoadapt/N/, port base+N)")
    parser.add_argument("--port-base", type=int, default=DEFAULT_PORT_BASE, help="telemetry port base (default 7447)")
    parser.add_argument("--host", default="127.0.0.1", help="host of the fcu's zenoh router (default 127.0.0.1)")
    parser.add_argument("--router", default=None, help="connect to this standalone router endpoint instead, e.g. tcp/10.0.0.2:7447")


def tool_config_from_args(args: Any) -> dict[str, Any]:
    return tool_config_dict(args.instance, args.port_base, args.host, router=args.router)
