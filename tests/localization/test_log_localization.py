"""`lmplace localize --log`'s numbers come from the library: LogLocalization (the RMSE after
convergence is the RMSE of the errors from the update it converged on)."""

from __future__ import annotations

import numpy as np
import pytest

from lmplace.localization.runs import LogLocalization
from lmplace.localization.trials import RunTrace


def _trace(errors):
    errors = np.asarray(errors, float)
    n = len(errors)
    return RunTrace(fraction=np.zeros(n), error_m=errors, heading_error_rad=np.zeros(n),
                    n_eff=np.zeros(n), estimates=np.zeros((n, 3)), radius_m=1.5)


def test_rmse_after_convergence_is_over_the_updates_from_convergence_on():
    trace = _trace([5.0, 3.0, 0.4, 0.3, 0.0])
    result = LogLocalization(trace, n_scans=9, converged_m=1.0,
                             converged_at=trace.convergence(1.0))
    assert result.converged_at == 3
    assert result.rmse_after_convergence_m == pytest.approx(np.sqrt((0.16 + 0.09) / 3))
    line = result.line()
    assert line.startswith(f"RMSE {trace.rmse_m:.3f} m, max error 5.000 m, converged after "
                           "3 updates")
    assert "(RMSE after convergence 0.289 m)" in line


def test_a_run_that_never_converges_says_so():
    trace = _trace([5.0, 3.0, 2.0])
    result = LogLocalization(trace, 3, 1.0, trace.convergence(1.0))
    assert result.converged_at is None and result.rmse_after_convergence_m is None
    assert result.line().endswith("did not converge (error below 1 m to the end)")
