"""The tables of docs/protocol.md that come from code, generated so the document cannot drift: the parameter
table (the fcu's ParamStore at the configuration defaults), the default stream rates of both GCS-facing
links (`streams.link_rates`), and the mission-protocol messages (what `mission_link.decode` makes of each one
received, which message `mission_link.encode` sends for each typed output, with the protocol's constants).

`python -m fcu.daemon.protocol_docs` prints both blocks with their markers; `--write docs/protocol.md`
replaces them in place. tests/test_protocol_doc.py checks the document holds exactly what this generates.
"""
from __future__ import annotations

import argparse
import sys

from pymavlink.dialects.v20 import common as mav

from fcu.commander import build_param_store
from fcu.commander import mission_items as mi
from fcu.commander import mission_protocol as mp
from fcu.commander.params import INT32

from . import mission_link
from .streams import link_rates

MARKERS = {
    "params": ("<!-- BEGIN GENERATED: parameters (python -m fcu.daemon.protocol_docs) -->",
               "<!-- END GENERATED: parameters -->"),
    "streams": ("<!-- BEGIN GENERATED: streams (python -m fcu.daemon.protocol_docs) -->",
                "<!-- END GENERATED: streams -->"),
    "missions": ("<!-- BEGIN GENERATED: missions (python -m fcu.daemon.protocol_docs) -->",
                 "<!-- END GENERATED: missions -->"),
    "attitude": ("<!-- BEGIN GENERATED: attitude (python -m fcu.daemon.protocol_docs) -->",
                 "<!-- END GENERATED: attitude -->"),
}


def _num(v) -> str:
    return str(int(v)) if isinstance(v, bool) or isinstance(v, int) else repr(float(v))


def _range(spec) -> str:
    lo, hi = spec.min, spec.max
    if lo is None and hi is None:
        return "any"
    if hi is None:
        return f"{'>' if spec.min_exclusive else '≥'} {_num(lo)}"
    if lo is None:
        return f"≤ {_num(hi)}"
    return f"{'(' if spec.min_exclusive else '['}{_num(lo)}, {_num(hi)}]"


def param_table(store) -> str:
    """Markdown table of every parameter in index order (the PARAM_VALUE param_index)."""
    rows = ["| index | name | type | default | range | unit | meaning | config key |",
            "|---:|---|---|---:|---|---|---|---|"]
    for i, name in enumerate(store.names()):
        s = store.spec(name)
        default = int(s.default) if s.type == INT32 else float(s.default)
        rng = "read-only" if s.readonly else _range(s)
        rows.append(f"| {i} | `{name}` | {'INT32' if s.type == INT32 else 'REAL32'} | {_num(default)} | {rng} | "
                    f"{s.unit} | {s.description} | {f'`{s.config_key}`' if s.config_key else ''} |")
    return "\n".join(rows)


def stream_table(off_rates: dict, gcs_rates: dict) -> str:
    """Markdown table of the default stream rates (Hz of vehicle time) per link."""
    rows = ["| message (id) | offboard-API link 14540+N | GCS link 14550 |", "|---|---:|---:|"]
    for msgid in sorted(set(off_rates) | set(gcs_rates)):
        name = mav.mavlink_map[msgid].msgname
        rows.append(f"| {name} ({msgid}) | {off_rates.get(msgid, 0.0):g} Hz | {gcs_rates.get(msgid, 0.0):g} Hz |")
    return "\n".join(rows)


# What the fcu does with each mission message (PX4 mavlink_mission.cpp; details in docs/missions.md). The
# numbers come from fcu/commander/mission_protocol.py.
_MAX = ", ".join(f"{mi.TYPE_NAMES[k]} {v}" for k, v in mp.MAX_COUNT.items())
MISSION_WHEN = {
    "MISSION_COUNT": f"in: starts an upload (at most {_MAX} items; 0 clears the plan). Out: the answer to "
                     "MISSION_REQUEST_LIST, with the plan id (opaque_id)",
    "MISSION_REQUEST_INT": f"in: a download asks for an item. Out: an upload asks for the next item, again every "
                           f"{mp.RETRY_TIMEOUT_S * 1000:g} ms until it comes",
    "MISSION_REQUEST": "legacy: as MISSION_REQUEST_INT, float items (MISSION_ITEM); the link switches mode",
    "MISSION_ITEM_INT": "in: an uploaded item (global frames, or MAV_FRAME_MISSION). Out: a downloaded item",
    "MISSION_ITEM": "legacy: as MISSION_ITEM_INT with float degrees",
    "MISSION_ACK": "in: ends a download (or cancels an upload). Out: ends an upload (ACCEPTED with the plan id, or "
                   "the MAV_MISSION_RESULT refusing it), answers CLEAR_ALL",
    "MISSION_REQUEST_LIST": "starts a download: MISSION_COUNT, then the items requested",
    "MISSION_CLEAR_ALL": "clears one plan, or all (MAV_MISSION_TYPE_ALL); MISSION_ACK ACCEPTED",
    "MISSION_SET_CURRENT": "sets the mission's current item; MISSION_CURRENT at once",
    "MISSION_CURRENT": f"on every link every {mp.SLOW_RATE_S:g} s and at each change: current item, total "
                       f"({mp.UINT16_MAX} without a mission), mission_state",
    "MISSION_ITEM_REACHED": f"once per item the navigator reports reached, the last one repeated "
                            f"{mp.REACHED_REPEATS} times at {1 / mp.SLOW_RATE_S:g} Hz, on every link "
                            "(AUTO.MISSION: fcu/commander/auto_mission.py)",
    "MISSION_WRITE_PARTIAL_LIST": "ignored (PX4 has no handler)",
    "MISSION_REQUEST_PARTIAL_LIST": "ignored (PX4 has no handler)",
}
_MISSION_OUT_SAMPLES = (mp.MissionCount(0, 0, 0), mp.MissionRequest(0, 0, 0), mp.MissionRequest(0, 0, 0, int_mode=False),
                        mi.MissionItem(0, mi.FRAME_MISSION, mi.NAV_DELAY),
                        mi.MissionItem(0, mi.FRAME_MISSION, mi.NAV_DELAY, int_mode=False), mp.MissionAck(0, 0, 0),
                        mp.MissionCurrent(0, 0), mp.MissionItemReached(0))


def mission_table() -> str:
    """Markdown table of the mission-protocol messages: the typed input `mission_link.decode` makes of each one
    received, the typed output `mission_link.encode` sends as it, and what the fcu does (MISSION_WHEN)."""
    received = {}
    for msgid in mission_link.MISSION_MESSAGE_IDS:
        cls = mav.mavlink_map[msgid]
        msg = cls(*[0] * len(cls.fieldnames))
        received[msgid] = type(mission_link.decode(msg)[1]).__name__
    m = mav.MAVLink(None)
    sent: dict = {}
    for typed in _MISSION_OUT_SAMPLES:
        msgid = mission_link.encode(m, typed).get_msgId()
        sent.setdefault(msgid, type(typed).__name__)
    rows = ["| message (id) | received as | sent from | what the fcu does |", "|---|---|---|---|"]
    for msgid in sorted(set(received) | set(sent)):
        name = mav.mavlink_map[msgid].msgname
        rows.append(f"| {name} ({msgid}) | {received.get(msgid, '—')} | {sent.get(msgid, '—')} | "
                    f"{MISSION_WHEN[name]} |")
    return "\n".join(rows)


# SET_ATTITUDE_TARGET samples: (type_mask, q, body rates, thrust, thrust_body, who sends it). The table says what the
# fcu's decode (setpoint_decode.decode_attitude_target) and attitude offboard (fcu/commander/attitude_offboard.py) make
# of each one, by running them.
_NAN = float("nan")
_LEVEL = (1.0, 0.0, 0.0, 0.0)
_ATTITUDE_SAMPLES = (
    (7, _LEVEL, (0.0, 0.0, 0.0), 0.5, None, "MAVSDK `set_attitude`"),
    (3, _LEVEL, (0.0, 0.0, 0.3), 0.5, None, ""),
    (0, _LEVEL, (0.1, 0.2, 0.3), 0.5, None, ""),
    (128, _LEVEL, (0.1, 0.2, 0.3), 0.5, None, "MAVSDK `set_attitude_rate`"),
    (7 | 64, _LEVEL, (0.0, 0.0, 0.0), 0.5, None, ""),
    (7 | 32, _LEVEL, (0.0, 0.0, 0.0), 0.0, (0.0, 0.0, -0.4), ""),
    (128 | 1, _LEVEL, (0.1, 0.2, 0.3), 0.5, None, ""),
    (255, _LEVEL, (0.0, 0.0, 0.0), 0.5, None, ""),
    (7, (_NAN, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, None, "NaN quaternion"),
    (7, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, None, "zero quaternion"),
    (7, _LEVEL, (0.0, 0.0, 0.0), 1e38, None, ""),
    (7, _LEVEL, (0.0, 0.0, 0.0), -1.0, None, ""),
)


def _bits(mask: int) -> str:
    names = [(1, "ROLL_RATE"), (2, "PITCH_RATE"), (4, "YAW_RATE"), (32, "THRUST_BODY_SET"), (64, "THROTTLE"),
             (128, "ATTITUDE")]
    got = [n + ("" if b == 32 else " ignored") for b, n in names if mask & b]
    return ", ".join(got) if got else "none"


def _num_text(v) -> str:
    return "NaN" if v != v else f"{v:g}"


def attitude_table() -> str:
    """Markdown table: sample SET_ATTITUDE_TARGET messages and what the fcu flies (or why it refuses them)."""
    from fcu.commander.attitude_offboard import AttitudeOffboard
    from .setpoint_decode import decode_attitude_target
    rows = ["| type_mask | bits set | q (w, x, y, z) | body rates (rad/s) | thrust | example | the fcu |",
            "|---:|---|---|---|---|---|---|"]
    ident = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    for mask, q, rates, thrust, tb, who in _ATTITUDE_SAMPLES:
        msg = dict(target_system=1, target_component=1, type_mask=mask, q=q, body_roll_rate=rates[0],
                   body_pitch_rate=rates[1], body_yaw_rate=rates[2], thrust=thrust)
        if tb is not None:
            msg["thrust_body"] = tb
        dec = decode_attitude_target(msg)
        if not dec.accepted:
            what = f"refused: \"{dec.reason}\""
        else:
            att = AttitudeOffboard()
            why = att.accept(0.0, dec.setpoint, ident)
            if why is not None:
                what = f"refused: \"{why}\""
            else:
                ref = att.setpoint
                src = "q_d" if dec.setpoint.attitude else "the attitude being tracked (the vehicle's at first)"
                if ref.body_rates is not None:
                    ff = "Ω_d = (" + ", ".join(f"{c:g}" for c in ref.body_rates) + ") body, R_d turning with it"
                elif ref.yaw_rate:
                    ff = f"yaw rate {ref.yaw_rate:g} about world z (PX4's yaw_sp_move_rate)"
                else:
                    ff = "Ω_d = 0"
                what = f"flown: R_d from {src}; {ff}; thrust t = {ref.thrust_norm:g}"
        qs = ", ".join(_num_text(c) for c in q)
        rs = ", ".join(_num_text(c) for c in rates)
        th = _num_text(thrust) if tb is None else "thrust_body " + ", ".join(_num_text(c) for c in tb)
        rows.append(f"| {mask} | {_bits(mask)} | {qs} | {rs} | {th} | {who} | {what} |")
    return "\n".join(rows)


def blocks(cfg=None) -> dict:
    """{"params": ..., "streams": ...}: each block with its begin/end markers, for the default config."""
    if cfg is None:
        from geoadapt.config import default_config
        cfg = default_config()
    tables = {"params": param_table(build_param_store(cfg, sysid=1)), "streams": stream_table(*link_rates(cfg)),
              "missions": mission_table(), "attitude": attitude_table()}
    return {k: f"{MARKERS[k][0]}\n{tables[k]}\n{MARKERS[k][1]}" for k in MARKERS}


def extract(doc: str, which: str) -> str | None:
    """The block `which` as it stands in `doc` (markers included), or None if a marker is missing."""
    begin, end = MARKERS[which]
    i, j = doc.find(begin), doc.find(end)
    if i < 0 or j < i:
        return None
    return doc[i:j + len(end)]


def update(doc: str, cfg=None) -> str:
    """`doc` with every generated block replaced by the current one (ValueError if a marker is missing)."""
    for which, text in blocks(cfg).items():
        old = extract(doc, which)
        if old is None:
            raise ValueError(f"no {which} markers in the document")
        doc = doc.replace(old, text)
    return doc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m fcu.daemon.protocol_docs",
                                description="Print the generated tables of docs/protocol.md, or rewrite them "
                                            "in place. Example: python -m fcu.daemon.protocol_docs --write "
                                            "docs/protocol.md")
    p.add_argument("--write", metavar="PATH", help="replace the generated blocks in this file")
    args = p.parse_args(argv)
    if args.write:
        with open(args.write, encoding="utf-8") as fh:
            doc = fh.read()
        try:
            new = update(doc)
        except ValueError as e:
            print(f"protocol_docs: {args.write}: {e}", file=sys.stderr)
            return 2
        with open(args.write, "w", encoding="utf-8") as fh:
            fh.write(new)
        return 0
    print("\n\n".join(blocks().values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
