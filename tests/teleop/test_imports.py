"""The real-time nodes load no plotting or offline-analysis library (matplotlib, ruptures) and no foxglove-sdk
until a live view or recording is asked for: start-up stays fast and the base install suffices."""

from __future__ import annotations

import subprocess
import sys


def test_real_time_node_modules_import_no_plotting_or_offline_libraries() -> None:
    code = ("import teleop.node_slave, teleop.node_master, teleop.cli_slave, teleop.cli_master, teleop.cli_observe, "
            "teleop.observer, teleop.telemetry.hub, teleop.telemetry.sinks, teleop.telemetry.channels, plant.link\n"
            "import sys\n"
            "print(sorted(m for m in ('matplotlib', 'ruptures', 'foxglove', 'mcap') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
