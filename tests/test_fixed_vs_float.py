"""The fixed-point emulator against the float predictor, within a bound derived from the spec's
widths (``fixed_float_bound.py``), on random models across QuantSpecs.

Bit-exact tests (emulator vs kernel, emulator vs a literal reference) all consume the same
``FixedERT`` constants, so a wrong constant passes them alike; this test holds the fixed result
to the float model instead.  Faces where a sample point lies within its error of a pixel
boundary (a read may flip) are counted and left out; on every other face each landmark must be
within the bound.
"""

import numpy as np
import pytest
from fixed_float_bound import fixed_float_bound

from hwcodesign.ert import random_model
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.verify import emulate, to_pixels

NARROW = dict(shape_bits=24, shape_frac=20, mean_frac=16, coef_bits=16, coef_frac=12,
              recip_frac=16, delta_bits=14, delta_frac=12, leaf_bits=12, out_frac=4,
              acc_overflow="wrap")

#: spec, and the fewest of the 1000 faces that must be checkable (no read can flip) for each
#: of the three models.  Measured: checkable faces with 1, 5, 12 landmarks; the largest
#: difference / bound over them.
SPECS = {
    "default": (QuantSpec(), 700),                                    # 923, 802, 817; 0.98
    "per_leaf 12-bit": (QuantSpec(leaf_bits=12), 200),                # 403, 255, 239; 0.81
    "per_cascade 16-bit": (QuantSpec(leaf_scale="per_cascade"), 700),  # 900, 785, 788; 0.98
    # per_model 14-bit: 588, 413, 389; 0.87
    "per_model 14-bit": (QuantSpec(leaf_bits=14, leaf_scale="per_model"), 300),
    "narrow": (QuantSpec(**NARROW), 150),                             # 276, 180, 189; 0.98
}


@pytest.fixture(scope="module")
def faces():
    """A noise image (every pixel differs from its neighbours, so a moved sample point reads
    another value) and 1000 boxes from 3 to 100 pixels wide, partly outside the image."""
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (120, 160), dtype=np.uint8)
    size = np.exp(rng.uniform(np.log(3), np.log(100), 1000)).astype(np.int64)
    corner = np.stack([rng.integers(-20, 100, 1000), rng.integers(-20, 80, 1000)], axis=1)
    extent = np.stack([size, (size * rng.uniform(0.8, 1.25, 1000)).astype(np.int64)], axis=1)
    return image, np.concatenate([corner, corner + extent], axis=1)


def _model(n_landmarks: int):
    return random_model(n_landmarks, n_landmarks=n_landmarks, n_cascades=4, n_trees=8, depth=3,
                        pool_size=20)


def beyond_bound(model, spec, fixed, image, boxes):
    """(faces checked, faces with a landmark beyond the bound, largest difference / bound)."""
    bound = fixed_float_bound(model, spec, image, boxes)
    got = to_pixels(emulate(fixed, image, boxes), spec.out_frac)
    diff = np.abs(got - bound.float_landmarks)
    checked = ~bound.flip_possible
    beyond = (diff > bound.pixels).any(axis=(1, 2)) & checked
    ratio = float((diff[checked] / bound.pixels[checked]).max()) if checked.any() else 0.0
    return int(checked.sum()), int(beyond.sum()), ratio


@pytest.mark.parametrize("name", SPECS)
@pytest.mark.parametrize("n_landmarks", [1, 5, 12])
def test_emulator_stays_within_the_analytic_bound_of_the_float_predictor(faces, name,
                                                                        n_landmarks):
    spec, fewest = SPECS[name]
    model = _model(n_landmarks)
    checked, beyond, ratio = beyond_bound(model, spec, quantize_ert(model, spec), *faces)
    assert beyond == 0, f"{beyond} of {checked} faces beyond the bound (worst {ratio:.3f}x)"
    assert checked >= fewest, f"only {checked} faces checkable"


def test_the_bound_is_not_vacuous(faces):
    """With the default spec the bound stays under 0.01 px (measured 0.0075 on 100-pixel boxes:
    2^-8 of the output floor plus 16-bit leaf rounding), and the fixed result comes within 2 %
    of it somewhere: a looser derivation would let a wrong constant hide under it."""
    spec, model = QuantSpec(), _model(5)
    bound = fixed_float_bound(model, spec, *faces)
    assert bound.pixels[~bound.flip_possible].max() < 0.01
    assert beyond_bound(model, spec, quantize_ert(model, spec), *faces)[2] > 0.95  # 0.977


def _leaf_shift(fixed):
    fixed.cascades[1].leaf_shift += 1                 # a shift off by one


def _recip(fixed):
    fixed.recip += fixed.recip >> 8                   # the fit's reciprocal 0.4 % too large


def _threshold(fixed):
    fixed.cascades[2].thresh_q += 1                   # ceil instead of floor for whole t


def _offsets(fixed):
    fixed.cascades[0].deltas_q += fixed.cascades[0].deltas_q >> 10   # 0.1 % too far


def _mean(fixed):
    fixed.mean_q += 1 << (fixed.spec.shape_frac - 10)  # the mean shape 2^-10 box off


def _centred_mean(fixed):
    fixed.fq = fixed.fq + (fixed.fq >> 8)             # the fit's mean 0.4 % too large


@pytest.mark.parametrize("spec", [QuantSpec(), QuantSpec(**NARROW)], ids=["default", "narrow"])
@pytest.mark.parametrize("plant", [_leaf_shift, _recip, _threshold, _offsets, _mean,
                                   _centred_mean], ids=lambda f: f.__name__.strip("_"))
def test_a_wrong_shared_constant_breaks_the_bound(faces, spec, plant):
    """A FixedERT constant planted wrong (every bit-exact comparison would consume it alike)
    puts faces beyond the bound: measured 7 to 802 faces of the 180 to 802 checked."""
    model = _model(5)
    fixed = quantize_ert(model, spec)
    plant(fixed)
    checked, beyond, _ = beyond_bound(model, spec, fixed, *faces)
    assert beyond > 0
