"""The Foxglove layout shipped in ``docs/foxglove-layout.json``: force, score and state on one screen.

Built with foxglove-sdk's layout types (``foxglove.layouts``: panel configs
under the app's own key names), then written in the format the Foxglove app
exports and imports (*Layouts -> Import from file*): ``configById`` (each
panel's config under an id ``"<PanelType>!<id>"``, its title under
``foxglovePanelTitle``, and for Lichtblick, the open-source fork of Foxglove
Studio, also under ``lichtblickPanelTitle``), ``layout`` (the react-mosaic tree: ``first``,
``second``, ``direction``, ``splitPercentage``), ``globalVariables``,
``userNodes``, ``playbackConfig`` — what the app's *Export layout* writes::

    python -m teleop.telemetry.layout docs/foxglove-layout.json

Top to bottom: the force (every sensor sample and the slave's estimate),
KR_opt with its threshold (the collision is where the score crosses it; the
``clamp_engaged`` step marks it), the safety state as a state-transition band
(COLLISION_CLAMPED shows the collision, HOLD/FAULT their cause in the
``detail`` next to it) with the collision events; on the right the axis
position and velocity, the operator's command, the link latency and the log.
Every message path names a field of the channel's schema
(:mod:`teleop.telemetry.channels`); a test checks that.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from teleop.telemetry import channels as tc

#: (channel, field) of every message path in the layout
PATHS: tuple[tuple[tc.ChannelSpec, str], ...] = (
    (tc.RIG_FORCE, "force_n"), (tc.FEEDBACK, "force_n"),
    (tc.DETECTOR, "kr_opt"), (tc.DETECTOR, "threshold"), (tc.DETECTOR, "clamp_engaged"),
    (tc.SAFETY, "state_name"), (tc.SAFETY, "detail"), (tc.COLLISION, "kr_opt"),
    (tc.RIG_AXIS, "pos_m"), (tc.RIG_AXIS, "vel_mps"),
    (tc.OPERATOR_COMMAND, "force_cmd_n"), (tc.OPERATOR_COMMAND, "deadman"),
    (tc.LINK_LATENCY, "latency_p99_ms"),
)

_STATE_COLOURS = {"DISABLED": "#9e9e9e", "FOLLOWING": "#4caf50", "COLLISION_CLAMPED": "#e53935",
                  "HOLD": "#fb8c00", "FAULT": "#6a1b9a"}


def _path(spec: tc.ChannelSpec, field: str, select: str = "") -> str:
    assert (spec, field) in PATHS
    return f"{spec.topic}{select}.{field}"


def build_layout() -> Any:
    """The layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as fl

    def plot(title: str, series: list[Any], **kw: Any) -> Any:
        # the legend beside the plot: floating (the default) it covers the start of the curves
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True, legend_display="left",
                                                              is_synced=True, sidebar_dimension=200, **kw))

    def s(value: str, label: str, **kw: Any) -> Any:
        return fl.PlotSeries(value=value, label=label, enabled=True, timestamp_method="receiveTime", **kw)

    force = plot("Reduction force Fz (N): tissue +, bone contact -", [
        s(_path(tc.RIG_FORCE, "force_n"), "sensor sample (100 Hz)", color="#1e88e5"),
        s(_path(tc.FEEDBACK, "force_n"), "slave estimate", color="#90caf9", line_style="dashed"),
    ])
    score = plot("Detector: KR_opt and its threshold (collision where the score crosses it)", [
        s(_path(tc.DETECTOR, "kr_opt"), "KR_opt", color="#fb8c00"),
        s(_path(tc.DETECTOR, "threshold"), "threshold", color="#e53935", line_style="dashed"),
        s(_path(tc.DETECTOR, "clamp_engaged"), "clamp engaged (0/1)", color="#6a1b9a",
          line_interpolation="step"),
    ])
    states = [fl.StateTransitionsDiscreteCustomState(value=k, label=k, color=v) for k, v in _STATE_COLOURS.items()]
    state = fl.StateTransitionsPanel(title="Safety state (red band: collision clamped) and collision events",
                                     config=fl.StateTransitionsConfig(is_synced=True, show_legend=True, paths=[
        fl.StateTransitionsSeries(value=_path(tc.SAFETY, "state_name"), label="safety state",
                                  timestamp_method="receiveTime",
                                  custom_states=fl.StateTransitionsDiscreteCustomStates(states=states)),
        fl.StateTransitionsSeries(value=_path(tc.COLLISION, "kr_opt"), label="collision event (KR_opt)",
                                  timestamp_method="receiveTime"),
    ]))
    cause = fl.RawMessagesPanel(title="Safety status: state, active faults, cause",
                                config=fl.RawMessagesConfig(topic_path=tc.SAFETY.topic))
    axis = plot("Axis: position (m), velocity (m/s)", [
        s(_path(tc.RIG_AXIS, "pos_m"), "position (m)"), s(_path(tc.RIG_AXIS, "vel_mps"), "velocity (m/s)"),
    ])
    operator = plot("Operator: commanded force (N), deadman", [
        s(_path(tc.OPERATOR_COMMAND, "force_cmd_n"), "force command (N)"),
        s(_path(tc.OPERATOR_COMMAND, "deadman"), "deadman held (0/1)", line_interpolation="step"),
    ])
    latency = plot("Link latency p99 (ms): the master's commands at the slave", [
        s(_path(tc.LINK_LATENCY, "latency_p99_ms", '{stream=="command"}'), "command p99 (ms)")])
    logs = fl.LogPanel(title="Log", config=fl.LogConfig(topic_to_render=tc.LOG.topic))
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=force), fl.SplitItem(proportion=3, content=score),
        fl.SplitItem(proportion=1.5, content=state),
    ])
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1.2, content=cause), fl.SplitItem(proportion=1, content=axis),
        fl.SplitItem(proportion=1, content=operator), fl.SplitItem(proportion=0.8, content=latency),
        fl.SplitItem(proportion=1, content=logs),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=left), fl.SplitItem(proportion=1, content=right),
    ]))


#: the app's panel type where it differs from foxglove-sdk's ``panelType`` (the Log panel is "RosOut" in the app)
_APP_PANEL_TYPE = {"Log": "RosOut"}
#: the key of a panel's user-chosen title inside its config (the app's PANEL_TITLE_CONFIG_KEY)
PANEL_TITLE_KEY = "foxglovePanelTitle"
#: the same key in Lichtblick, the open-source fork of Foxglove Studio (it reads only its own)
LICHTBLICK_PANEL_TITLE_KEY = "lichtblickPanelTitle"


def app_layout(sdk_layout: dict[str, Any]) -> dict[str, Any]:
    """foxglove-sdk's layout JSON (``content`` tree of splits and panels) -> the app's export format.

    A split of n items becomes a chain of binary mosaic nodes: the first item
    against the rest, ``splitPercentage`` its share of the proportions. Panel
    ids are ``<PanelType>!<name>`` with a stable name from the panel's place
    in the tree (the app accepts any unique suffix).
    """
    config_by_id: dict[str, dict[str, Any]] = {}

    def panel(node: dict[str, Any], where: str) -> str:
        kind = _APP_PANEL_TYPE.get(node["panelType"], node["panelType"])
        pid = f"{kind}!{where}"
        config = dict(node.get("config") or {})
        if node.get("title"):
            config[PANEL_TITLE_KEY] = config[LICHTBLICK_PANEL_TITLE_KEY] = node["title"]
        config_by_id[pid] = config
        return pid

    def tree(node: dict[str, Any], where: str) -> Any:
        if node.get("type") == "panel":
            return panel(node, where)
        items = node["items"]
        if not items:
            raise ValueError("a split without items")

        def chain(k: int) -> Any:
            first = tree(items[k]["content"], f"{where}{k}")
            if k == len(items) - 1:
                return first
            rest = sum(float(it.get("proportion", 1.0)) for it in items[k:])
            share = float(items[k].get("proportion", 1.0)) / rest
            return {"first": first, "second": chain(k + 1), "direction": node["direction"],
                    "splitPercentage": round(100.0 * share, 3)}

        return chain(0)

    root = tree(sdk_layout["content"], "p")
    return {"configById": config_by_id, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": root}


def layout_json() -> str:
    """The layout file's text in the app's export format (pretty-printed, stable)."""
    import json

    return json.dumps(app_layout(json.loads(build_layout().to_json())), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m teleop.telemetry.layout FILE.json", file=sys.stderr)
        return 2
    Path(args[0]).write_text(layout_json(), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
