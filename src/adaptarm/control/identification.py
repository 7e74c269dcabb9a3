"""What a law can say it has identified: the excitation gate's settings.

A row of the row-decoupled parameterisation (Eqs. 5-7) is identified only where the motion
excites it; the drift monitor, the real-time controller and metrics.json report an estimate of
such a row only then (:mod:`adaptarm.analysis.excitation` computes the measure). The gate's
window and threshold live here, below every layer that reads them.
"""

from __future__ import annotations

#: what metrics.json says instead of an estimate whose rows the motion has not excited
NOT_EXCITED = "not excited"
#: the drift monitor's excitation gate (:mod:`adaptarm.analysis.excitation`): window T, s, and
#: threshold on lambda_min / lambda_max of the windowed information matrix normalised by its
#: diagonal (calibrated in :mod:`adaptarm.analysis.excitation`)
EXCITATION_WINDOW = 5.0
EXCITATION_THRESHOLD = 1e-3


def excitation_settings(config: dict | None) -> tuple[float, float]:
    """(window, threshold) of the excitation gate (:mod:`adaptarm.analysis.excitation`) from a
    ``[drift_monitor]`` table: ``excitation_window`` (s, default :data:`EXCITATION_WINDOW`) and
    ``excitation_threshold`` (default :data:`EXCITATION_THRESHOLD`)."""
    cfg = config or {}
    w, th = cfg.get("excitation_window"), cfg.get("excitation_threshold")
    return (
        EXCITATION_WINDOW if w is None else float(w),
        EXCITATION_THRESHOLD if th is None else float(th),
    )


__all__ = ["NOT_EXCITED", "EXCITATION_WINDOW", "EXCITATION_THRESHOLD", "excitation_settings"]
