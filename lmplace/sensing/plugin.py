"""Built-in plugin: the likelihood-field sensor and the reflector scanner."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


def _likelihood_field(**options):
    from lmplace.sensing.likelihood_field import LikelihoodFieldSensor

    return LikelihoodFieldSensor(**options)


def _reflector(**options):
    from lmplace.sensing.reflector import ReflectorSensor

    return ReflectorSensor(**options)


#: What the reflector scanner observes (the CLI reads it without importing the class).
_reflector.observes = "landmarks"


@hookimpl
def lmplace_register_sensors(register):
    # options from the class's signature, imported only when they are first checked
    register("likelihood-field", _likelihood_field,
             options="lmplace.sensing.likelihood_field:LikelihoodFieldSensor",
             summary="laser likelihood field with landmark detection (paper eq. 7-8)")
    register("reflector", _reflector, options="lmplace.sensing.reflector:ReflectorSensor",
             summary="360-degree reflector scanner: range and bearing to each reflector in view "
                     "(landmark-only, incidence limit, angular resolution)")
