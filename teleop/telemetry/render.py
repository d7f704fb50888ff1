"""Render a recorded session (MCAP) as one figure: force, detector score with threshold, safety state.

The panels are those of the shipped Foxglove layout (docs/foxglove-layout.json),
drawn with matplotlib from the recorded channels — so a session can be looked
at without the Foxglove app, and ``demo --record`` draws its ``demo.png`` with
it::

    python -m teleop.telemetry.render session.mcap view.png

Times are seconds from ``t0`` (the master's start in the demo; else the first
message), on the recording's log time (the wall clock). The collision event is
a vertical line in every panel; bone contact, detection and cue (when given,
e.g. from the demo's summary) are distinct markers, and an inset zooms the
force around them.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from teleop.core.errors import UserError

_STATE_COLOURS = {"DISABLED": "#9e9e9e", "FOLLOWING": "#4caf50", "COLLISION_CLAMPED": "#e53935",
                  "HOLD": "#fb8c00", "FAULT": "#6a1b9a"}
#: marker name -> (label, colour, line style)
MARKERS = {"contact_time_s": ("bone contact (rig's ground truth)", "black", ":"),
           "detection_time_s": ("detection (slave)", "#e53935", "--"),
           "cue_time_s": ("collision cue (master)", "#8e24aa", "-.")}


def read_channels(path: str | Path, topics: tuple[str, ...]) -> dict[str, list[tuple[float, dict[str, Any]]]]:
    """``topic -> [(log time s, record), ...]`` for the given topics of an MCAP recording.

    Raises
    ------
    UserError
        Missing or unreadable file, not an MCAP file.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    out: dict[str, list[tuple[float, dict[str, Any]]]] = defaultdict(list)
    p = Path(path)
    try:
        with p.open("rb") as f:
            for _s, channel, message in make_reader(f).iter_messages(topics=list(topics)):
                out[channel.topic].append((message.log_time * 1e-9, json.loads(message.data)))
    except FileNotFoundError:
        raise UserError(f"{p}: no such file") from None
    except (McapError, OSError, ValueError) as exc:
        raise UserError(f"{p}: cannot read the MCAP recording: {exc}") from None
    return out


def render_session(path: str | Path, out: str | Path, *, t0_wall_s: float | None = None,
                   markers: dict[str, float | None] | None = None, title: str = "") -> None:
    """Draw the recording at ``path`` into the image ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ch = read_channels(path, ("/rig/force", "/slave/feedback", "/slave/detector", "/slave/safety",
                              "/slave/collision"))
    if not ch.get("/rig/force") and not ch.get("/slave/feedback"):
        raise UserError(f"{path}: no force channel (/rig/force or /slave/feedback) to draw")
    firsts = [v[0][0] for v in ch.values() if v]
    t0 = t0_wall_s if t0_wall_s is not None else min(firsts)

    def series(topic: str, field: str) -> tuple[list[float], list[float]]:
        pts = [(t - t0, r[field]) for t, r in ch.get(topic, []) if r.get(field) is not None]
        return [p[0] for p in pts], [float(p[1]) for p in pts]

    fig, (ax_f, ax_k, ax_s) = plt.subplots(3, 1, sharex=True, figsize=(10, 7.5),
                                           gridspec_kw={"height_ratios": [3, 3, 1]})
    tf, ff = series("/rig/force", "force_n")
    if tf:
        ax_f.plot(tf, ff, lw=0.9, color="#1e88e5", label="Fz, every sensor sample")
    te, fe = series("/slave/feedback", "force_n")
    if te:
        ax_f.plot(te, fe, lw=0.7, color="#90caf9", ls="--", label="slave's force estimate (feedback)")
    ax_f.set_ylabel("Fz (N)\ntissue +, bone contact −")
    ax_f.axhline(0.0, color="0.7", lw=0.5)

    # the detector's score (the channel's field is named kr_opt: it predates the detector registry);
    # NaN while the detector warms up is recorded as null and not drawn
    tk, kk = series("/slave/detector", "kr_opt")
    tt, th = series("/slave/detector", "threshold")
    if tk:
        ax_k.plot(tk, kk, lw=0.9, color="#fb8c00", label="detector score")
    if tt:
        ax_k.plot(tt, th, lw=1.0, color="#e53935", ls="--", label=f"threshold {th[0]:g}")
    ax_k.set_ylabel("detector score")

    states = [(t - t0, r["state_name"]) for t, r in ch.get("/slave/safety", [])]
    end = max([*(tf or te), *(t for t, _ in states)] or [1.0])
    for (t_a, name), nxt in zip(states, [*states[1:], (end, "")]):
        ax_s.axvspan(t_a, nxt[0], color=_STATE_COLOURS.get(name, "0.8"), lw=0)
    seen = {name for _, name in states}
    for name, colour in _STATE_COLOURS.items():
        if name in seen:
            ax_s.plot([], [], color=colour, lw=6, label=name)
    ax_s.set_yticks([])
    ax_s.set_ylabel("safety\nstate")
    ax_s.set_xlabel("time (s)" + (" since the master started" if t0_wall_s is not None else ""))
    ax_s.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, frameon=False)

    events = [t - t0 for t, _ in ch.get("/slave/collision", [])]
    for ax in (ax_f, ax_k, ax_s):
        for i, t in enumerate(events):
            ax.axvline(t, color="#b71c1c", lw=1.6, alpha=0.6,
                       label="collision event" if ax is not ax_s and i == 0 else None)
        for key, value in (markers or {}).items():
            if value is not None and key in MARKERS and ax is not ax_s:
                label, colour, style = MARKERS[key]
                ax.axvline(value, color=colour, ls=style, lw=1.0, label=label if ax is ax_f else None)
    zoom = [v for v in (markers or {}).values() if v is not None] or events
    if tf and zoom:
        lo, hi = min(zoom) - 0.15, max(zoom) + 0.15
        inset = ax_f.inset_axes((0.62, 0.5, 0.36, 0.46))
        pts = [(t, f) for t, f in zip(tf, ff) if lo <= t <= hi]
        if pts:
            inset.plot([p[0] for p in pts], [p[1] for p in pts], ".-", ms=2.5, lw=0.8, color="#1e88e5")
            for key, value in (markers or {}).items():
                if value is not None and key in MARKERS:
                    _, colour, style = MARKERS[key]
                    inset.axvline(value, color=colour, ls=style, lw=1.0)
            for t in events:
                inset.axvline(t, color="#b71c1c", lw=1.6, alpha=0.6)
            inset.set_xlim(lo, hi)
            inset.set_title("zoom: contact → detection → cue", fontsize=8)
            inset.tick_params(labelsize=7)
    ax_f.legend(loc="lower left", fontsize=8)
    ax_k.legend(loc="upper left", fontsize=8)
    fig.suptitle(title or f"{Path(path).name}: force, detector score and safety state "
                 "(panels of docs/foxglove-layout.json, drawn from the recorded channels)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (2, 3):
        print("usage: python -m teleop.telemetry.render SESSION.mcap OUT.png [summary.json]", file=sys.stderr)
        return 2
    try:
        markers: dict[str, float | None] = {}
        t0 = None
        if len(args) == 3:
            summary = json.loads(Path(args[2]).read_text())
            t0 = summary.get("t0_wall_s")
            markers = {k: summary.get(k) for k in MARKERS}
        render_session(args[0], args[1], t0_wall_s=t0, markers=markers)
    except UserError as exc:
        print(f"render: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
