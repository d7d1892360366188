"""MCL's compiled resampler, AMCL's KLD sampling, resample interval and minimum range."""

from __future__ import annotations

import numpy as np
import pytest
from test_mcl import _run

from lmplace.errors import InputError
from lmplace.localization.mcl import MonteCarloLocalizer


def test_compiled_resampler_reproduces_filterpys_runs(symmetric_room, sensor):
    *_, fast = _run(symmetric_room, sensor, (), 5, n=2000, resampler="systematic")
    *_, ref = _run(symmetric_room, sensor, (), 5, n=2000, resampler="filterpy-systematic")
    assert np.array_equal(fast.particles, ref.particles)


def test_kld_shrinks_the_particle_set_once_localized(unique_room, sensor):
    kld = {"min_particles": 100, "max_particles": 4000, "pf_err": 0.05, "pf_z": 0.99}
    near, _, mcl = _run(unique_room, sensor, (), 2, n=4000, kld=kld)
    assert 100 <= len(mcl.particles) < 1000  # converged: few bins occupied
    assert mcl.diagnostics()["n_particles"] == len(mcl.particles)
    assert near > 0.8
    _, _, again = _run(unique_room, sensor, (), 2, n=4000, kld=kld)
    assert np.array_equal(again.particles, mcl.particles)  # seeded


def test_resample_interval_and_min_range(unique_room, sensor):
    *_, every = _run(unique_room, sensor, (), 1, n=500)
    *_, third = _run(unique_room, sensor, (), 1, n=500, resample_interval=3)
    assert every.n_resamples == 8 and third.n_resamples == 2
    mcl = MonteCarloLocalizer(unique_room, sensor, min_range_m=1.5)
    scan = sensor.simulate(unique_room, (), np.array([2.0, 2.0, 0.0]), np.random.default_rng(0))
    used = scan.ranges[mcl.select_beams(scan)]
    assert len(used) and used.min() >= 1.5


@pytest.mark.parametrize("options, field", [
    ({"kld": {"min_particles": 10}}, "kld"),
    ({"kld": {"min_particles": 900, "max_particles": 100, "pf_err": 0.05, "pf_z": 0.99}},
     "kld"),
    ({"resample_interval": 0}, "resample_interval"),
    ({"min_range_m": -1.0}, "min_range_m"),
    ({"resampler": "magic"}, "resampler"),
])
def test_bad_options_name_the_field(unique_room, sensor, options, field):
    with pytest.raises(InputError) as err:
        MonteCarloLocalizer(unique_room, sensor, **options)
    assert err.value.field == field
