"""Plots a reader can read: labelled axes, legends, a threshold line, the state on its own axis."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from teleop.cli import main


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seen: list[Any] = []
    real_close = plt.close

    def keep(fig: Any = None) -> None:
        seen.append(fig)
        real_close(fig)

    monkeypatch.setattr(plt, "close", keep)
    return seen


def test_simulate_plot_labels_every_axis_and_keeps_the_state_off_the_kr_axis(
        tmp_path: Path, figures: list[Any], capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim.png"
    assert main(["simulate", "--experiment", "4.5", "--plot", str(out)]) == 0
    assert out.stat().st_size > 0
    (fig,) = [f for f in figures if f is not None]
    axes = fig.axes
    assert len(axes) == 4
    for ax in axes:
        assert ax.get_ylabel(), "every axis says what it shows"
    assert axes[-1].get_xlabel()
    kr = axes[2]
    labels = [ln.get_label() for ln in kr.get_lines()]
    assert any("threshold" in lb for lb in labels) and not any("state" in lb for lb in labels)
    assert [t.get_text() for t in axes[3].get_yticklabels()][:2] == ["DISABLED", "FOLLOWING"]
    legend = axes[0].get_legend() or axes[1].get_legend()
    assert legend is not None and any("contact" in t.get_text() for t in legend.get_texts())
