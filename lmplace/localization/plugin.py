"""Built-in plugin: the mcl and reflector localizers."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


def _mcl(map, sensor, landmark_ids=(), **options):
    """Factory of the ``mcl`` localizer: ``(map, sensor, landmark_ids=(), **options)``."""
    from lmplace.localization.mcl import make_mcl

    return make_mcl(map, sensor, landmark_ids, **options)


def _reflector(map, sensor, landmark_ids=(), **options):
    """Factory of the ``reflector`` localizer (constellation matching, then an EKF)."""
    from lmplace.localization.reflector import ReflectorLocalizer

    return ReflectorLocalizer(map, sensor, landmark_ids, **options)


#: ``lmplace localize`` gives it no preset options (the presets are MCL's settings).
_reflector.uses_presets = False
#: Studies record its fixes, false fixes and refusals (lmplace.study.reflector).
_reflector.reports_fix = True


@hookimpl
def lmplace_register_localizers(register):
    # options from MonteCarloLocalizer's signature (after map, sensor, landmark_ids), imported
    # only when they are first checked
    register("mcl", _mcl, options="lmplace.localization.mcl:MonteCarloLocalizer",
             summary="Monte Carlo localization, likelihood field with landmark beams")
    register("reflector", _reflector,
             options="lmplace.localization.reflector:ReflectorLocalizer",
             summary="reflector navigation: global fix by constellation matching (every "
                     "hypothesis, ambiguity reported), EKF tracking, re-localization")
