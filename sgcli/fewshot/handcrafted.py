"""The handcrafted embedder: colour, shape and texture of a masked crop, no weights.

The embedded default embedder, runnable without any download. A crop's feature
is the concatenation of seven blocks, each L2-normalised and scaled by the
square root of its weight, so that the cosine of two features is the
weight-averaged cosine of their blocks:

- colour (CIE Lab, over the mask pixels, the silhouette's blended rim
  excluded): a joint histogram of the hue angle atan2(b*, a*) and the
  saturation chroma / L* (``saturation``, the default since issue 13: a darker
  or brighter exposure scales chroma and L* together, so the ratio stays where
  chroma itself moves bins; ``saturation=False`` bins chroma as before) and a
  lightness histogram, both bilinearly soft-binned so that small tint and
  exposure shifts move mass between neighbouring bins instead of flipping it;
- shape (the crop's mask, which is scaled to its box, so every descriptor is
  scale-invariant and, except for sampling, rotation-invariant): RBF-encoded
  scalars (inertia elongation, min-area-rectangle aspect, solidity, extent,
  circularity, hole fraction, log Hu moments 1-4) and the radial profiles of
  the mask pixels and of its boundary around the centroid;
- texture (on the luminance inside the eroded mask, block-averaged to
  ``texture_size`` pixels and divided by its mean so that exposure cancels):
  rotation-invariant uniform LBP histograms at two scales, RBF-encoded gradient energy and gradient-orientation coherence
  (magnitudes of the 2nd and 4th circular harmonics of the orientation
  distribution, rotation-invariant) at three scales, and a histogram of the
  normalised luminance.

Scalars are encoded by Gaussian radial basis functions (a soft one-hot over
evenly spaced centres), so the cosine of two encodings is a Gaussian kernel
of the scalars' difference instead of being dominated by the largest value.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from sgcli.errors import ConfigError
from sgcli.fewshot.base import Embedder, l2_normalise


@dataclass(frozen=True)
class HandcraftedConfig:
    """Settings of the handcrafted features (all change the features)."""

    input_size: int = 64  # crop side in pixels (a multiple of 4)
    hue_bins: int = 12  # circular bins of the Lab hue angle atan2(b*, a*)
    chroma_bins: int = 4  # bins of the Lab chroma over [0, chroma_max] (or saturation, [0, saturation_max])
    chroma_max: float = 80.0  # chroma of the last chroma bin (8-bit Lab units; more is clipped)
    saturation_max: float = 1.5  # chroma / L* of the last saturation bin (more is clipped)
    lightness_bins: int = 6  # bins of L* over its full range
    rbf_centres: int = 6  # Gaussian RBF centres per shape / texture scalar
    radial_bins: int = 8  # bins of each radial profile
    texture_size: int = 32  # side of the luminance image for texture (divides input_size)
    lbp_threshold: float = 0.04  # LBP: a neighbour is "brighter" above centre * (1 + this)
    w_hue_chroma: float = 0.6  # weight of the joint hue x chroma histogram
    w_lightness: float = 0.2  # weight of the lightness histogram
    w_shape_scalars: float = 0.5  # weight of the RBF-encoded shape scalars
    w_radial: float = 0.3  # weight of the two radial profiles
    w_lbp: float = 0.8  # weight of the LBP histograms
    w_gradient: float = 0.4  # weight of the RBF-encoded gradient energy and coherence
    w_luminance: float = 0.2  # weight of the normalised-luminance histogram
    saturation: bool = True  # hue x chroma / L* (exposure-invariant) instead of hue x chroma
    relative_lightness: bool = False  # L* / its mean over the mask instead of L*

    def __post_init__(self) -> None:
        if self.input_size < 16 or self.input_size % 4:
            raise ConfigError(
                f"handcrafted input size must be a multiple of 4 and >= 16, got {self.input_size}"
            )
        if self.texture_size < 8 or self.texture_size % 4 or self.input_size % self.texture_size:
            raise ConfigError(
                f"handcrafted texture size must divide the input size {self.input_size} and be "
                f"a multiple of 4 and >= 8, got {self.texture_size}"
            )
        for name in ("hue_bins", "chroma_bins", "lightness_bins", "rbf_centres", "radial_bins"):
            if getattr(self, name) < 2:
                raise ConfigError(f"handcrafted {name} must be >= 2, got {getattr(self, name)}")
        if self.chroma_max <= 0 or self.saturation_max <= 0:
            raise ConfigError("handcrafted chroma_max and saturation_max must be > 0")
        weights = [getattr(self, k) for k in self.__dataclass_fields__ if k.startswith("w_")]
        if min(weights) < 0 or sum(weights) <= 0:
            raise ConfigError("handcrafted block weights must be >= 0 and not all zero")

    def to_json(self) -> dict:
        return asdict(self)


# ---- small vectorised helpers -------------------------------------------------------------------


def _soft_index(x: np.ndarray, n: int, circular: bool):
    """Bilinear soft binning of values in bin units (centres at 0..n-1): (lo, hi, w_lo, w_hi)."""
    if circular:
        x = np.mod(x, n)
        lo = np.floor(x)
        frac = x - lo
        lo = lo.astype(np.int64) % n
        hi = (lo + 1) % n
    else:
        x = np.clip(x, 0.0, n - 1.0)
        lo = np.minimum(np.floor(x), n - 2).astype(np.int64)
        frac = x - lo
        hi = lo + 1
    return lo, hi, 1.0 - frac, frac


def _hist1d(rows, x, n_rows: int, n: int, weights=None, circular: bool = False):
    """(n_rows, n) soft histograms of values ``x`` (bin units) belonging to ``rows``."""
    lo, hi, wl, wh = _soft_index(x, n, circular)
    if weights is not None:
        wl, wh = wl * weights, wh * weights
    base = rows * n
    idx = np.concatenate([base + lo, base + hi])
    return np.bincount(idx, np.concatenate([wl, wh]), n_rows * n).reshape(n_rows, n)


def _hist2d(rows, x, y, n_rows: int, nx: int, ny: int, circular_x: bool = False):
    """(n_rows, nx * ny) joint soft histograms of (x, y) in bin units."""
    xl, xh, wxl, wxh = _soft_index(x, nx, circular_x)
    yl, yh, wyl, wyh = _soft_index(y, ny, False)
    base = rows * (nx * ny)
    idx = np.concatenate(
        [base + xl * ny + yl, base + xl * ny + yh, base + xh * ny + yl, base + xh * ny + yh]
    )
    w = np.concatenate([wxl * wyl, wxl * wyh, wxh * wyl, wxh * wyh])
    return np.bincount(idx, w, n_rows * nx * ny).reshape(n_rows, nx * ny)


def _hellinger(hist: np.ndarray) -> np.ndarray:
    """Histograms as unit vectors whose dot product is the Bhattacharyya coefficient."""
    total = hist.sum(axis=1, keepdims=True)
    return np.sqrt(hist / np.maximum(total, 1e-12))


def _rbf(values: np.ndarray, lo: float, hi: float, k: int) -> np.ndarray:
    """(N, k) unit-norm Gaussian RBF encodings of scalars over [lo, hi]."""
    centres = np.linspace(lo, hi, k)
    sigma = (hi - lo) / (k - 1)
    v = np.clip(np.nan_to_num(values, nan=lo), lo - sigma, hi + sigma)
    enc = np.exp(-0.5 * ((v[:, None] - centres[None]) / sigma) ** 2)
    return l2_normalise(enc)


def _erode(mask: np.ndarray, steps: int) -> np.ndarray:
    """(N, H, W) bool masks eroded by ``steps`` pixels (4-neighbourhood), outside = empty."""
    m = mask
    for _ in range(steps):
        e = m.copy()
        e[:, 1:, :] &= m[:, :-1, :]
        e[:, :-1, :] &= m[:, 1:, :]
        e[:, :, 1:] &= m[:, :, :-1]
        e[:, :, :-1] &= m[:, :, 1:]
        e[:, 0, :] = e[:, -1, :] = False
        e[:, :, 0] = e[:, :, -1] = False
        m = e
    return m


def _or_fallback(inner: np.ndarray, outer: np.ndarray, min_pixels: int = 4) -> np.ndarray:
    """``inner`` masks, or ``outer`` for the rows where ``inner`` keeps too few pixels."""
    few = inner.reshape(len(inner), -1).sum(axis=1) < min_pixels
    if few.any():
        inner = inner.copy()
        inner[few] = outer[few]
    return inner


def _pool(x: np.ndarray, f: int) -> np.ndarray:
    """(N, H, W) -> (N, H / f, W / f) block means."""
    if f == 1:
        return x
    if f == 2:
        return 0.25 * (x[:, ::2, ::2] + x[:, 1::2, ::2] + x[:, ::2, 1::2] + x[:, 1::2, 1::2])
    n, h, w = x.shape
    return x.reshape(n, h // f, f, w // f, f).mean(axis=(2, 4))


def _pool_mask(m: np.ndarray, f: int) -> np.ndarray:
    """(N, H, W) bool -> (N, H / f, W / f): blocks wholly inside the mask."""
    if f == 1:
        return m
    n, h, w = m.shape
    return m.reshape(n, h // f, f, w // f, f).all(axis=(2, 4))


# ---- the embedder -------------------------------------------------------------------------------

#: crops per vectorised pass (bounds the memory of the temporaries)
_CHUNK = 128
#: colour histograms first count 8-bit Lab values quantised to 2**(8 - _CODE_SHIFT) levels
_CODE_SHIFT = 2
_CODES = 256 >> _CODE_SHIFT

#: LBP neighbours (dy, dx), in circular order
_RING = ((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))
#: (lo, hi) ranges of the shape scalars' RBF encodings
_SHAPE_RANGES = (
    (0.0, 1.0),  # inertia elongation sqrt(lambda_min / lambda_max)
    (0.0, 1.0),  # min-area-rectangle aspect short / long
    (0.7, 1.0),  # solidity: filled area / convex hull area
    (0.45, 1.0),  # extent: filled area / min-area-rectangle area
    (0.3, 0.95),  # circularity 4 pi A / P^2 (on the pixel boundary)
    (0.0, 0.4),  # hole fraction: 1 - area / filled area
    (-0.85, -0.3),  # log10 Hu 1 (a disc: -0.80)
    (-3.5, -0.5),  # log10 Hu 2
    (-8.0, -2.0),  # log10 Hu 3
    (-9.0, -3.0),  # log10 Hu 4
)
#: (lo, hi) ranges of the texture scalars, per level: log10 gradient energy, c2, c4
_GRADIENT_RANGES = ((-1.6, -0.2), (0.0, 1.0), (0.0, 1.0))


class HandcraftedEmbedder(Embedder):
    """Colour histograms, shape descriptors and texture statistics of masked crops."""

    name = "handcrafted"

    def __init__(self, config: HandcraftedConfig | None = None) -> None:
        self.settings = config or HandcraftedConfig()
        self.input_size = self.settings.input_size
        self._ab_map, self._l_map = _colour_maps(self.settings)
        self.dim = int(self.embed(*_dummy(self.input_size)).shape[1])

    def config(self) -> dict:
        return {"name": self.name, **self.settings.to_json()}

    # ---- blocks ---------------------------------------------------------------------------------

    def embed(self, crops: np.ndarray, masks: np.ndarray) -> np.ndarray:
        crops = np.asarray(crops)
        masks = np.asarray(masks, bool)
        s = self.input_size
        if crops.ndim != 4 or crops.shape[1:] != (s, s, 3) or crops.dtype != np.uint8:
            raise ValueError(
                f"handcrafted: crops {crops.shape} {crops.dtype}, expected (N, {s}, {s}, 3) uint8"
            )
        if masks.shape != crops.shape[:3]:
            raise ValueError(f"handcrafted: masks {masks.shape}, expected {crops.shape[:3]}")
        if len(crops) == 0:
            return np.zeros((0, self.dim), np.float32)
        chunks = [
            self._embed(crops[i : i + _CHUNK], masks[i : i + _CHUNK])
            for i in range(0, len(crops), _CHUNK)
        ]
        return np.concatenate(chunks)

    def _embed(self, crops: np.ndarray, masks: np.ndarray) -> np.ndarray:
        n, s = len(crops), self.input_size
        # A mask that came out empty (a degenerate resize): fall back to the non-black pixels.
        empty = ~masks.reshape(n, -1).any(axis=1)
        if empty.any():
            masks = masks.copy()
            masks[empty] = crops[empty].any(axis=-1)
            still = ~masks.reshape(n, -1).any(axis=1)
            masks[still] = True
        c = self.settings
        lab = cv2.cvtColor(np.ascontiguousarray(crops).reshape(n * s, s, 3), cv2.COLOR_RGB2LAB)
        lab = lab.reshape(n, s, s, 3)
        blocks = [
            (c.w_hue_chroma, c.w_lightness, self._colour(lab, masks)),
            (c.w_shape_scalars, c.w_radial, self._shape(masks)),
        ]
        texture = self._texture(lab[..., 0].astype(np.float32), masks)
        parts = []
        for w1, w2, (b1, b2) in blocks:
            parts += [(w1, b1), (w2, b2)]
        parts += list(zip((c.w_lbp, c.w_gradient, c.w_luminance), texture))
        features = np.concatenate([math.sqrt(w) * l2_normalise(b) for w, b in parts], axis=1)
        return l2_normalise(features)

    def _colour(self, lab: np.ndarray, masks: np.ndarray):
        n = len(lab)
        inner = _or_fallback(_erode(masks, 1), masks)  # the rim blends with the background
        rows, ys, xs = np.nonzero(inner)
        c = self.settings
        px = lab[rows, ys, xs] >> _CODE_SHIFT
        if c.saturation:
            hue_chroma = self._hue_saturation(lab, rows, ys, xs, n)
        else:
            # Histograms of quantised codes, then one matrix product does the soft binning.
            ab = px[:, 1].astype(np.int64) * _CODES + px[:, 2]
            ab_counts = np.bincount(rows * _CODES**2 + ab, minlength=n * _CODES**2)
            hue_chroma = ab_counts.reshape(n, _CODES**2).astype(np.float32) @ self._ab_map
        if c.relative_lightness:
            light = lab[rows, ys, xs, 0].astype(np.float32)
            mean = np.bincount(rows, light, n) / np.maximum(np.bincount(rows, minlength=n), 1)
            rel = light / np.maximum(mean[rows], 1.0)  # 1 = the mask's mean
            lightness = _hist1d(rows, rel * ((c.lightness_bins - 1) / 2.0), n, c.lightness_bins)
        else:
            l_counts = np.bincount(rows * _CODES + px[:, 0], minlength=n * _CODES)
            lightness = l_counts.reshape(n, _CODES).astype(np.float32) @ self._l_map
        return _hellinger(hue_chroma), _hellinger(lightness)

    def _hue_saturation(self, lab, rows, ys, xs, n) -> np.ndarray:
        """(n, hue x saturation bins) soft histograms of hue and chroma / L*.

        A darker or brighter exposure scales L* and chroma together, so their
        ratio (a saturation) stays about put where chroma itself moves bins.
        Saturation bins span 0..``saturation_max`` (more is clipped into the last one).
        """
        c = self.settings
        px = lab[rows, ys, xs].astype(np.float32)
        light = px[:, 0] * (100.0 / 255.0)  # OpenCV's 8-bit L* is 255/100 of L*
        a, b = px[:, 1] - 128.0, px[:, 2] - 128.0
        hue = np.arctan2(b, a) * (c.hue_bins / (2 * math.pi))
        saturation = np.hypot(a, b) / np.maximum(light, 5.0)
        bins = saturation * ((c.chroma_bins - 1) / c.saturation_max)
        return _hist2d(rows, hue, bins, n, c.hue_bins, c.chroma_bins, circular_x=True)

    def _shape(self, masks: np.ndarray):
        c = self.settings
        n, s, _ = masks.shape
        scalars = np.zeros((n, len(_SHAPE_RANGES)))
        centroid = np.zeros((n, 3))  # x, y, area
        boundary = masks & ~_erode(masks, 1)
        m8 = masks.astype(np.uint8)
        for i in range(n):
            scalars[i], centroid[i] = _shape_scalars(m8[i])
        cx, cy, area = centroid.T
        # Radial profiles around the centroid. Mask pixels in units of the equal-area radius,
        # on 2x2 blocks weighted by their mask fraction (4x fewer samples, same profile).
        frac = _pool(masks.astype(np.float32), 2)
        rows, ys, xs = np.nonzero(frac)
        r_eq = np.sqrt(np.maximum(area, 1.0) / math.pi)
        d = np.hypot(2 * ys + 0.5 - cy[rows], 2 * xs + 0.5 - cx[rows]) / r_eq[rows]
        interior = _hist1d(
            rows, d * ((c.radial_bins - 1) / 2.0), n, c.radial_bins, frac[rows, ys, xs]
        )
        rows_b, ys_b, xs_b = np.nonzero(boundary)
        db = np.hypot(ys_b - cy[rows_b], xs_b - cx[rows_b])
        mean_b = np.bincount(rows_b, db, n) / np.maximum(np.bincount(rows_b, minlength=n), 1)
        rel = db / np.maximum(mean_b[rows_b], 1e-6)  # 1 = a circle's boundary
        edge = _hist1d(rows_b, (rel - 0.4) * ((c.radial_bins - 1) / 1.4), n, c.radial_bins)
        encoded = np.concatenate(
            [
                _rbf(scalars[:, j], lo, hi, c.rbf_centres)
                for j, (lo, hi) in enumerate(_SHAPE_RANGES)
            ],
            axis=1,
        )
        radial = np.concatenate([_hellinger(interior), _hellinger(edge)], axis=1)
        return encoded, radial

    def _texture(self, lightness: np.ndarray, masks: np.ndarray):
        c = self.settings
        n = len(lightness)
        factor = self.input_size // c.texture_size
        inner = _or_fallback(_erode(masks, 2), masks)  # the silhouette's edge is not texture
        lum, inner = _pool(lightness, factor), _pool_mask(inner, factor)
        inner = _or_fallback(inner, _pool(masks.astype(np.float32), factor) > 0.5)
        count = np.maximum(inner.sum(axis=(1, 2)), 1)
        mean = np.where(inner, lum, 0).sum(axis=(1, 2)) / count
        lum = lum / np.maximum(mean, 1.0)[:, None, None]  # exposure cancels
        lbps, grads = [], []
        level_l, level_m = lum, inner
        for level in range(3):
            if level:
                level_l, level_m = _pool(level_l, 2), _pool_mask(level_m, 2)
                level_m = _or_fallback(level_m, _pool(inner.astype(np.float32), 2**level) > 0.5)
            if level < 2:
                lbps.append(_lbp_hist(level_l, level_m, c.lbp_threshold))
            grads.append(_gradient_stats(level_l, level_m))
        g = np.concatenate(grads, axis=1)  # per level: log energy, c2, c4
        ranges = _GRADIENT_RANGES * len(grads)
        gradient = np.concatenate(
            [_rbf(g[:, j], lo, hi, c.rbf_centres) for j, (lo, hi) in enumerate(ranges)], axis=1
        )
        rows = np.nonzero(inner)[0]
        luminance = _hist1d(rows, lum[inner] * (7 / 2.0), n, 8)  # 8 bins over [0, 2] x mean
        return np.concatenate(lbps, axis=1), gradient, _hellinger(luminance)


def _colour_maps(c: HandcraftedConfig) -> tuple[np.ndarray, np.ndarray]:
    """Soft-binning matrices: (codes^2, hue x chroma bins) of (a*, b*), (codes, L bins) of L*."""
    centre = (np.arange(_CODES) + 0.5) * (1 << _CODE_SHIFT)  # 8-bit value of each code
    a, b = np.meshgrid(centre - 128.0, centre - 128.0, indexing="ij")
    a, b = a.ravel(), b.ravel()
    rows = np.arange(len(a))
    hue = np.arctan2(b, a) * (c.hue_bins / (2 * math.pi))
    chroma = np.hypot(a, b) * ((c.chroma_bins - 1) / c.chroma_max)
    ab_map = _hist2d(rows, hue, chroma, len(a), c.hue_bins, c.chroma_bins, circular_x=True)
    lightness = centre * ((c.lightness_bins - 1) / 255.0)
    l_map = _hist1d(np.arange(_CODES), lightness, _CODES, c.lightness_bins)
    return ab_map.astype(np.float32), l_map.astype(np.float32)


def _shape_scalars(mask: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float]]:
    """The shape scalars of one (S, S) uint8 mask (``_SHAPE_RANGES`` order) and (cx, cy, area)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    moments = cv2.moments(mask, binaryImage=True)
    area = moments["m00"]
    out = np.zeros(len(_SHAPE_RANGES))
    if not contours or area == 0:
        half = (mask.shape[0] - 1) / 2
        return out, (half, half, 0.0)
    centroid = (moments["m10"] / area, moments["m01"] / area, area)
    points = np.concatenate(contours)
    filled = np.zeros_like(mask)
    cv2.drawContours(filled, contours, -1, 1, thickness=-1)
    filled_area = max(float(cv2.countNonZero(filled)), area)
    # Polygon areas run through the boundary pixels' centres: add half a pixel per boundary pixel.
    poly_area = sum(cv2.contourArea(k) for k in contours) + 0.5 * len(points)
    hull = cv2.convexHull(points)
    hull_area = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True)
    (_, _), (rw, rh), _ = cv2.minAreaRect(points)
    rw, rh = rw + 1.0, rh + 1.0  # pixel centres to pixel edges
    perimeter = sum(cv2.arcLength(k, True) for k in contours)
    mu20, mu02, mu11 = moments["mu20"], moments["mu02"], moments["mu11"]
    root = math.sqrt(max((mu20 - mu02) ** 2 + 4 * mu11**2, 0.0))
    lam1, lam2 = (mu20 + mu02 + root) / 2, (mu20 + mu02 - root) / 2
    hu = cv2.HuMoments(moments).ravel()
    out[0] = math.sqrt(max(lam2, 0.0) / lam1) if lam1 > 0 else 1.0
    out[1] = min(rw, rh) / max(rw, rh)
    out[2] = min(poly_area / max(hull_area, 1e-6), 1.0)
    out[3] = min(poly_area / (rw * rh), 1.0)
    out[4] = min(4 * math.pi * poly_area / max(perimeter, 1e-6) ** 2, 1.0) if perimeter else 1.0
    out[5] = 1.0 - area / filled_area
    out[6:10] = np.log10(np.abs(hu[:4]) + 1e-12)
    return out, centroid


def _lbp_table() -> np.ndarray:
    """(256,) LBP code -> rotation-invariant uniform code: the number of ones, or 9 if not uniform."""
    codes = np.arange(256)
    bits = (codes[:, None] >> np.arange(8)[None]) & 1
    transitions = (bits != np.roll(bits, 1, axis=1)).sum(axis=1)
    return np.where(transitions <= 2, bits.sum(axis=1), 9).astype(np.int64)


_LBP_RIU = _lbp_table()


def _lbp_hist(lum: np.ndarray, mask: np.ndarray, threshold: float) -> np.ndarray:
    """(N, 10) Hellinger histograms of rotation-invariant uniform LBP codes (P=8, R=1)."""
    n, h, w = lum.shape
    level = lum[:, 1:-1, 1:-1] * np.float32(1 + threshold)
    code = np.zeros(level.shape, np.uint8)
    for k, (dy, dx) in enumerate(_RING):
        brighter = lum[:, 1 + dy : h - 1 + dy, 1 + dx : w - 1 + dx] > level
        code |= brighter.view(np.uint8) << np.uint8(k)
    inner = mask[:, 1:-1, 1:-1]
    rows = np.nonzero(inner)[0]
    hist = np.bincount(rows * 10 + _LBP_RIU[code[inner]], minlength=n * 10).reshape(n, 10)
    return _hellinger(hist.astype(np.float64))


def _gradient_stats(lum: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N, 3): log10 mean gradient magnitude, 2nd and 4th orientation harmonics' coherence."""
    n = len(lum)
    inner = mask[:, 1:-1, 1:-1]
    rows = np.nonzero(inner)[0]
    gx = 0.5 * (lum[:, 1:-1, 2:][inner] - lum[:, 1:-1, :-2][inner])
    gy = 0.5 * (lum[:, 2:, 1:-1][inner] - lum[:, :-2, 1:-1][inner])
    mag2 = gx * gx + gy * gy
    # |g|^2 e^{2i theta} = (gx + i gy)^2; |g|^2 e^{4i theta} = ((gx + i gy)^2)^2 / |g|^2.
    re2, im2 = gx * gx - gy * gy, 2 * gx * gy
    inv = 1.0 / np.maximum(mag2, 1e-12)
    re4, im4 = (re2 * re2 - im2 * im2) * inv, 2 * re2 * im2 * inv

    def total(values: np.ndarray) -> np.ndarray:
        return np.bincount(rows, values, n)

    count = np.maximum(np.bincount(rows, minlength=n), 1)
    energy = total(np.sqrt(mag2)) / count
    norm = np.maximum(total(mag2), 1e-12)
    c2 = np.hypot(total(re2), total(im2)) / norm
    c4 = np.hypot(total(re4), total(im4)) / norm
    return np.stack([np.log10(energy + 1e-4), c2, c4], axis=1)


def _dummy(size: int) -> tuple[np.ndarray, np.ndarray]:
    """One crop with a centred square mask, to size the feature."""
    crops = np.zeros((1, size, size, 3), np.uint8)
    masks = np.zeros((1, size, size), bool)
    q = size // 4
    masks[0, q:-q, q:-q] = True
    crops[0][masks[0]] = (128, 96, 64)
    return crops, masks
