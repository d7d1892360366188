"""Built-in plugin: the greedy placer, *min u*, and the paper's baselines."""

from __future__ import annotations

from lmplace.hookspecs import hookimpl


@hookimpl
def lmplace_register_placers(register):
    # imported here, not at module level: loading the plugin must stay cheap (`lmplace -h`)
    from lmplace.options import options_from
    from lmplace.placement.baselines import ContourPlacer, RandomPlacer, SpacePlacer
    from lmplace.placement.coverage_placers import CoveragePlacer, CoverageUniquenessPlacer
    from lmplace.placement.greedy import GreedyPlacer, MinUniquenessPlacer

    register("greedy", GreedyPlacer,
             summary="Algorithm 1: add the best candidate until the normalized gradient < epsilon")
    # min-u forwards **options to GreedyPlacer and sets the objective itself
    register("min-u", MinUniquenessPlacer, options=options_from(GreedyPlacer).without("objective"),
             summary="greedy on the minimum uniqueness (min u)")
    # the baselines share a constructor; each takes count and its own spacing parameter
    register("contour", ContourPlacer, options=options_from(ContourPlacer).without("region_m"),
             summary="uniform contour sampling: nearest next candidate, radius exclusion")
    register("space", SpacePlacer, options=options_from(SpacePlacer).without("radius_m"),
             summary="uniform space sampling: candidate nearest each square region's centre")
    register("random", RandomPlacer, options=options_from(RandomPlacer).without("region_m"),
             summary="random candidates with radius exclusion")
    # the integrator's rules (docs/reflectors.md); the CLI's --objective coverage is its own
    register("coverage", CoveragePlacer,
             summary="coverage first: every place sees >= min_visible landmarks (GDOP <= "
                     "max_gdop); at a larger count the rule is raised by one")
    register("coverage-uniqueness", CoverageUniquenessPlacer,
             summary="coverage and geometry first, then greedy on uniqueness until the "
                     "gradient rule stops")
