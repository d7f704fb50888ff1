"""The detection evaluation: run, calibrate, score, sweep, report.

- :func:`detection.evaluation.runner.evaluate`: the comparison over cases;
- :mod:`detection.evaluation.calibration`: the threshold rule (calibration split only);
- :mod:`detection.evaluation.report`: table, JSON and the markdown report with plots.
"""

from detection.evaluation.runner import EvalConfig, EvaluationResult, evaluate

__all__ = ["EvalConfig", "EvaluationResult", "evaluate"]
