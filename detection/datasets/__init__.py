"""The scenario suite of the detection evaluation (ruptures-style datasets).

Each :class:`Case` is a force recording with a known contact time or none,
generated deterministically from a seed by the simulated rig:

- :mod:`~detection.datasets.scenarios`: what each scenario does (the paper's
  19 experiments, noise levels, 1 kHz, irregular motion, contact right after a
  pause, speed changes, reversals, tremor, tissue-only sessions, sensor
  faults) and the ``quick`` / ``full`` suites;
- :mod:`~detection.datasets.generate`: scenario + seed -> Case with the rig;
- :mod:`~detection.datasets.motion`, :mod:`~detection.datasets.faults`: the
  scripted motion and the injected sensor faults.
"""

from detection.datasets.case import CALIBRATION, TEST, Case
from detection.datasets.scenarios import SUITES, Scenario, SuiteSpec, suite

__all__ = ["CALIBRATION", "TEST", "SUITES", "Case", "Scenario", "SuiteSpec", "suite"]
