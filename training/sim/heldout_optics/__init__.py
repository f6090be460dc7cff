"""The held-out image model: a second, independently written image formation for test sets only.

The simulator's scenes (a family's optical path excess OPL, µm, and absorbance, float32 (H, W)
on the padded canvas: what :mod:`celldepth.training.sim.simulate` hands its own renderer) are
imaged here by a model written from optics references, sharing no code with the simulator's
renderer (``render.py``, ``optics/``, ``illumination.py``, ``camera.py``). A network trained on
the simulator could learn that one renderer's intensity → height mapping; a test set imaged
here measures how much of its accuracy survives another image formation. It is never used
in training or in any choice (``celldepth.training.recipe.check_held_out`` refuses a training
part that names it); its test set is ``heldout-optics`` (celldepth.training.eval.testsets).

Model (:mod:`.abbe`, :mod:`.pupil`, :mod:`.specimen`, :mod:`.kohler`, :mod:`.scmos`):

- Object: the thin complex transmission t = exp(−A/2)·exp(i·2π·OPL/λ) of the absorbance A
  and the OPL (µm; the cells', plus 0–15 substrate particles per 20× field of this model's
  own: Gaussian, σ 0.3–2 µm, absorbance 0.05–0.5 and OPL 0–0.2 µm at the core).
- Partially coherent imaging by Abbe's method (Goodman, *Introduction to Fourier Optics*:
  coherent imaging through the pupil function, ch. 6; Born & Wolf, *Principles of Optics*:
  imaging with partially coherent light, ch. 10; equivalent to Hopkins' transmission
  cross-coefficients, Hopkins, Proc. R. Soc. A 217, 408, 1953): the image is
  the sum of the coherent images of the condenser's source points k, each the field
  v_k = F⁻¹[T(f)·P(f + k)] (the tilted illumination moves the object spectrum across the
  pupil P; the remaining phase ramp drops out of |v_k|²). The pupil is a circle of radius
  NA/λ with the defocus phase of angular-spectrum propagation 2π·Δz·(√((n/λ)² − |q|²) − n/λ)
  (Goodman ch. 3) and primary spherical aberration 2π·a·(6ρ⁴ − 6ρ² + 1) (a Zernike circle
  polynomial, Born & Wolf ch. 9). The field lives on the canvas grid (no frequencies above
  its Nyquist limit); the intensity is sampled at the pixel centres.
- Bright field: a filled condenser disc of NA_c = σ·NA, 12 source points on a sunflower
  pattern (one on axis when σ = 0: coherent); the focus is off by the drawn defocus.
- Zernike phase contrast (Zernike, Physica 9, 686, 1942; Born & Wolf ch. 8): 12 source points
  on the condenser annulus of radius ρ·NA; the pupil's phase ring at the same radius,
  width w·NA, attenuates (amplitude τ) and advances by a quarter wave (phase θ ≈ −π/2, the
  cells' path being a positive phase: positive, dark contrast) the direct light; the
  diffracted light that falls on the ring (the object's lowest frequencies, up to ≈ w·NA/λ)
  is treated alike: the halo and shade-off.
- Nomarski DIC (Preza, Snyder & Conchello, JOSA A 16, 2185, 1999): two mutually coherent
  copies of each source point's image, sheared by ±s/2 along a random direction, interfere with a
  bias retardation 2β: A_k = ½[v_k(x − s/2)·e^{iβ} − v_k(x + s/2)·e^{−iβ}], i.e.
  Ã_k = −i·Ṽ_k·sin(π f·s − β); background sin²β; 12 source points over a condenser disc.
- Köhler illumination (:mod:`.kohler`): a cos⁴-like fall-off 1/(1 + c·r²)² about a jittered
  axis plus a smooth quadratic non-uniformity.
- sCMOS / CMOS camera (:mod:`.scmos`; the EMVA 1288 standard, release 4.0; Huang et al.,
  Nat. Methods 10, 653, 2013, for sCMOS per-pixel noise): per-pixel gain non-uniformity,
  Poisson shot noise, dark signal, per-pixel read noise, hot pixels, per-column offsets, ADC,
  a nonlinear response (a gamma look-up table) and 8/12/16-bit output.

Ranges drawn per scene (:data:`.params.RANGES`; *typical* catalogue values where no source):
wavelength 450–650 nm; medium index 1.333–1.337; objective NA by pixel size (≥ 0.42 µm/px
10× 0.25–0.32, ≥ 0.21 20× 0.35–0.50, else 40× 0.55–0.75); condenser ratio σ = NA_c/NA
0.1–0.5 (bright field), 0.3–0.9 (DIC); bright-field defocus ±(0.5–2.0) µm, phase and DIC
focus error ±0.7 µm; spherical aberration ±0.25 waves; phase annulus ρ 0.3–0.6, ring width
w 0.08–0.2, ring amplitude τ 0.2–0.5, ring phase −π/2 ± 0.2 rad; DIC shear 0.3–0.9 of the
resolution λ/(2·NA) (a prism matched to its objective: ≈ 0.2–0.6 µm at 20×), any direction,
bias β 0.1–0.7 rad; cameras as in :data:`.scmos.SENSORS`.
"""

from __future__ import annotations

from celldepth.training.sim.heldout_optics.imaging import Imaged, ranges, render_scene
from celldepth.training.sim.heldout_optics.params import IMAGE_MODEL, MODES, VERSION

__all__ = ["IMAGE_MODEL", "MODES", "VERSION", "Imaged", "ranges", "render_scene"]
