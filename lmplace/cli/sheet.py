"""``lmplace sheet``: the installer's sheet of a layout (HTML, PNG figures, exports)."""

from __future__ import annotations

import typer

app = typer.Typer()

# Mount-point options, shared with ``lmplace place`` (docs/installing.md).
MountHeightOption = typer.Option(0.3, "--mount-height",
                                 help="Height of the laser plane (stripe centre), metres.")
StripeHitsOption = typer.Option(3, "--stripe-hits",
                                help="Beam hits the stripe must give at the detection range.")
DetectionRangeOption = typer.Option(None, "--detection-range",
                                    help="Range for --stripe-hits, metres (default: max range).")
LaserResolutionOption = typer.Option(None, "--laser-resolution-deg",
                                     help="Angle between beams of the real laser (default: the "
                                          "planning sensor's fov / (beams - 1)).")
StripeHeightOption = typer.Option(0.1, "--stripe-height",
                                  help="Vertical extent of the stripe, metres.")


def mount_options(height_m, k_hits, detection_range_m, resolution_deg, stripe_height_m):
    from lmplace.placement.mounts import MountOptions

    return MountOptions(height_m=height_m, k_hits=k_hits, detection_range_m=detection_range_m,
                        angular_resolution_deg=resolution_deg, stripe_height_m=stripe_height_m)
