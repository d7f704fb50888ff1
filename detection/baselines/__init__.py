"""The baselines compared with the paper's detector (all on :mod:`detection.contract`).

The registry that names them is :mod:`detection.registry`. The offline
hindsight bound (:class:`~detection.baselines.hindsight.HindsightBound`) is
not a detector and is separate.
"""

from __future__ import annotations

from detection.baselines.hindsight import HindsightBound
from detection.contract import SensorContext

__all__ = ["HINDSIGHT_KEY", "HindsightBound", "SensorContext"]

#: key of the offline bound in tables and on the command line
HINDSIGHT_KEY = "hindsight"
