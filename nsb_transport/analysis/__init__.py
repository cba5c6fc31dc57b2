"""Analysis of a run: online metrics (``metrics``) and the paper's Figs. 5 and 6 (``figures``,
imported on its own: it loads matplotlib)."""

from nsb_transport.analysis.metrics import ResultThresholds, RunMetrics

__all__ = ["ResultThresholds", "RunMetrics"]
