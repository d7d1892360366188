"""Former home of the MCL weight kernel; it now lives with the sensor model
(:mod:`lmplace.sensing._kernels`, docs/design.md "The observation model"). Re-exported here for
code written against this path."""

from lmplace.sensing._kernels import (  # noqa: F401
    LOG_SQRT_2PI,
    BeamBatch,
    TermTable,
    beam_batch,
    beam_term,
    beam_value,
    gather_sum,
    local_poses,
    log_likelihood,
    log_likelihood_numpy,
    term_tables,
)
