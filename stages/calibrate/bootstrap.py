"""Spread of ``T_CL`` under bootstrap resampling of the accepted views.

Without ground truth (a real recording), how much the estimate moves when
the views are resampled with replacement is the honest measure of how well
the session pins it down; it is reported beside the method's own covariance.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from hybridnav.datasets.errors import CalibrationError
from hybridnav.stages.calibrate.calibrate import CalibrationRun, run_method
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.posemath import local
from hybridnav.stages.calibrate.view_bootstrap import spread_of


def bootstrap_spread(run: CalibrationRun, K: np.ndarray, config: CalibrateConfig) -> dict[str, Any]:
    """Re-run the chosen method on ``config.bootstrap`` resamples of its accepted views.

    Reports the standard deviation of each tangent component of ``T_CL`` over the
    resamples and a robust one (1.4826 × MAD), which a few unlucky resamples (a bent
    board's view drawn three times) do not dominate.
    """
    method = run.chosen
    res = run.results[method]
    used = [v for v in run.views if res.outcomes[v.t_ns].accepted]
    rng = np.random.default_rng([config.seed, 7])
    quiet = (run.config or config).model_copy(update={"outlier_sigma": 1e9})
    deltas, failed = [], 0
    for _ in range(config.bootstrap):
        pick = rng.integers(0, len(used), len(used))
        sample = [replace(used[j], t_ns=k) for k, j in enumerate(pick)]
        try:
            T = run_method(method, sample, run.stand, K, res.T_C_L, quiet).T_C_L
        except CalibrationError:
            failed += 1
            continue
        deltas.append(local(res.T_C_L, T))
    if not deltas:
        return {"resamples": config.bootstrap, "failed": failed, "method": method}
    return {
        "method": method,
        "resamples": config.bootstrap,
        "failed": failed,
        **spread_of(np.array(deltas)),
    }
