"""Poultry fillet phantoms with embedded foreign bodies, and their pass through the rig twin.

The package holds one concept per module:

:mod:`~foodvision.sim.poultry.phantom`
    The product: fillet height fields (:func:`make_fillet`), contaminant
    ellipsoids (:func:`place_contaminant`), their layout on the belt
    (:func:`make_layout`) and its truth.
:mod:`~foodvision.sim.poultry.xray_lines`
    X-ray lines through the layout: path lengths, beam-hardened transmission,
    photon noise and the detector's fixed pattern (:func:`render_xray_lines`).
:mod:`~foodvision.sim.poultry.stripe`
    The laser stripe each CCD sees, with occlusion and a misaligned sheet
    (:func:`render_stripe_rows`), and the column windows and on-sensor
    centre-of-gravity rows of a 3-D smart camera (:func:`render_stripe_windows`).
:mod:`~foodvision.sim.poultry.fillet_pass`
    The pass block by block for a live source (:func:`iter_fillet_pass`) or
    into a recording's ``"profiles"`` segment (:func:`simulate_fillets`,
    ``foodvision rig simulate --fillets K``).

Their numba kernels are in the private ``_kernels`` module.  Data flow: this
package only produces data (recording files and a truth file); the pipeline in
:mod:`foodvision.xray` never reads the truth.  The stripe-row codec of the
recordings (:data:`ROW_SCALE`, :data:`ROW_MISSING`, :func:`encode_rows`) is
:mod:`foodvision.io.recording`'s; it is importable here too.
"""

from foodvision.io.recording import ROW_MISSING, ROW_SCALE, encode_rows
from foodvision.sim.poultry.fillet_pass import iter_fillet_pass, simulate_fillets
from foodvision.sim.poultry.phantom import (
    BONE_KINDS_REALISTIC,
    CATEGORIES,
    FILLET_FORMAT_VERSION,
    KIND_SIZE_RANGES_MM,
    PRODUCT_MIXES,
    SIZE_RANGES_MM,
    THICKNESS_RANGE_MM,
    Contaminant,
    Fillet,
    FilletLayout,
    make_fillet,
    make_layout,
    make_product,
    place_contaminant,
)
from foodvision.sim.poultry.stripe import (
    StripeCamera,
    StripeOptics,
    render_stripe_rows,
    render_stripe_windows,
    stripe_cameras,
)
from foodvision.sim.poultry.xray_lines import render_xray_lines, true_path_lengths

#: Alias of :func:`place_contaminant`.
_random_contaminant = place_contaminant

__all__ = ["CATEGORIES", "SIZE_RANGES_MM", "Contaminant", "Fillet", "FilletLayout", "make_fillet",
           "make_layout", "simulate_fillets", "render_xray_lines", "render_stripe_rows", "render_stripe_windows",
           "true_path_lengths", "FILLET_FORMAT_VERSION", "StripeOptics", "iter_fillet_pass", "StripeCamera",
           "stripe_cameras", "place_contaminant", "ROW_SCALE", "ROW_MISSING", "encode_rows", "make_product",
           "PRODUCT_MIXES", "BONE_KINDS_REALISTIC", "KIND_SIZE_RANGES_MM", "THICKNESS_RANGE_MM"]
