"""Analysis of a run: its online metrics (``metrics``), below the loop engine that feeds them; the
paper's Figs. 5 and 6, drawn from a run's bag, are ``nsb_transport.figures`` (above the bag)."""

from nsb_transport.analysis.metrics import ResultThresholds, RunMetrics

__all__ = ["ResultThresholds", "RunMetrics"]
