"""Every example configuration file in examples/ loads with the code that reads it."""

from __future__ import annotations

from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_slave_configuration_example_loads() -> None:
    from teleop.slave import SlaveConfig, load_config

    cfg = load_config(EXAMPLES / "slave.toml")
    assert isinstance(cfg, SlaveConfig) and cfg.detector == "default" and cfg.limits.max_speed_mps == 0.012


def test_zenoh_configuration_example_loads() -> None:
    import json

    from teleop.link.config import zenoh_config
    from teleop.transport_options import TransportOptions

    cfg = zenoh_config(TransportOptions(config_file=EXAMPLES / "zenoh-peer.json5"))
    data = json.loads(str(cfg))
    assert data["mode"] == "peer" and data["scouting"]["multicast"]["enabled"] is False


def test_device_map_example_loads() -> None:
    from haptics.device_map import load_device_map

    dm = load_device_map(EXAMPLES / "device-map.toml")
    assert dm.backend == "sdl" and dm.mapping.axis_index == 1 and dm.force_scale == 0.1
