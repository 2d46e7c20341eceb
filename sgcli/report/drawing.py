"""Pictures of the pipeline's decisions, drawn with OpenCV (drawing only: no file is read or written).

Every function takes and returns RGB ``uint8`` images ``(H, W, 3)``; write them
with ``cv2.imwrite(path, cv2.cvtColor(image, cv2.COLOR_RGB2BGR))`` (what
``sgcli.report.save_image`` does). Grasp rectangles are ``(x, y, theta, w, h)``
frame pixels (``sgcli.structures.rectangles``).

- :func:`draw_grasp`: one rectangle, its two jaw plates thick.
- :func:`grasp_overlay`: what ``sgcli grasp --overlay`` shows on the camera frame.
- :func:`episode_figure`: one few-shot episode as a single panel (see
  ``docs/visualize.md`` for what each part shows).
- :func:`bar_chart`: per-class bars with value labels.
"""

from __future__ import annotations

import colorsys
import math
import re
from collections.abc import Sequence

import cv2
import numpy as np

from sgcli.structures.rectangles import to_corners

Colour = tuple[int, int, int]

GREEN: Colour = (0, 230, 0)  # the predicted grasp
YELLOW: Colour = (255, 215, 0)  # the ground truth: its mask (dashed) and its grasps
WHITE: Colour = (255, 255, 255)  # the chosen candidate: white on a black rim, a pair no scene hides
BLACK: Colour = (0, 0, 0)
BACKGROUND: Colour = (28, 28, 32)
TEXT: Colour = (235, 235, 235)
MUTED: Colour = (160, 160, 170)
BAR: Colour = (66, 133, 244)
SERIES: tuple[Colour, ...] = ((66, 133, 244), (244, 160, 0), (52, 168, 83), (219, 68, 55))

FONT = cv2.FONT_HERSHEY_SIMPLEX
PAD = 8  # pixels between the parts of a figure
TITLE_H = 30  # the title line of an episode figure
LABEL_H = 20  # the caption line above each panel
MAX_GT_GRASPS = 5  # ground-truth grasps drawn per figure: the best-scored, spread over the target
TILE = 128  # support tile side, pixels
CAPTION_LINES = 3  # lines a support's caption may take (its key, broken after '/' and '#')


def palette(n: int) -> list[Colour]:
    """``n`` distinct saturated colours (golden-ratio hues), none close to the ground truth's yellow."""
    out, hue = [], 0.11
    while len(out) < n:
        hue = (hue + 0.618033988749895) % 1.0
        if 0.09 < hue < 0.22:  # orange-yellow to yellow-green: kept for the ground truth
            continue
        r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 1.0)
        out.append((int(255 * r), int(255 * g), int(255 * b)))
    return out


# ---- small drawing helpers --------------------------------------------------------------------

_SHIFT = 4  # sub-pixel bits of cv2 drawing calls


def _pt(xy) -> tuple[int, int]:
    return int(round(float(xy[0]) * (1 << _SHIFT))), int(round(float(xy[1]) * (1 << _SHIFT)))


def _ascii(text: str) -> str:
    """Hershey fonts draw ASCII only."""
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in str(text))


def text_width(text: str, scale: float = 0.45, thickness: int = 1) -> int:
    return cv2.getTextSize(_ascii(text), FONT, scale, thickness)[0][0]


def put_text(
    image: np.ndarray,
    text: str,
    org: tuple[int, int],
    scale: float = 0.45,
    colour: Colour = TEXT,
    thickness: int = 1,
    halo: Colour | None = None,
) -> None:
    """Text with its baseline at ``org`` (x, y), optionally on a dark halo for busy backgrounds."""
    text = _ascii(text)
    org = (int(org[0]), int(org[1]))
    if halo is not None:
        cv2.putText(image, text, org, FONT, scale, halo, thickness + 2, cv2.LINE_AA)
    cv2.putText(image, text, org, FONT, scale, colour, thickness, cv2.LINE_AA)


def _fit(text: str, width: int, scale: float, thickness: int = 1, keep_end: bool = False) -> str:
    """``text`` cut to fit ``width`` pixels, '..' marking the cut (at the end, or the start with keep_end)."""
    text = _ascii(text)
    if text_width(text, scale, thickness) <= width:
        return text
    if keep_end:
        while text and text_width(".." + text, scale, thickness) > width:
            text = text[1:]
        return ".." + text
    while text and text_width(text + "..", scale, thickness) > width:
        text = text[:-1]
    return text + ".."


def _tag(
    image: np.ndarray, text: str, x: float, y: float, colour: Colour, scale: float = 0.42
) -> None:
    """A label on a filled box of ``colour`` (baseline at y), black or white ink by the box's lightness."""
    text = _ascii(text)
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    x, y = int(round(x)), int(round(y))
    cv2.rectangle(image, (x - 2, y - th - 2), (x + tw + 1, y + base - 1), colour, -1)
    lightness = 0.299 * colour[0] + 0.587 * colour[1] + 0.114 * colour[2]
    cv2.putText(
        image, text, (x, y), FONT, scale, BLACK if lightness > 140 else WHITE, 1, cv2.LINE_AA
    )


def wrap_text(text: str, width: int, scale: float = 0.45, thickness: int = 1) -> list[str]:
    """Greedy word wrap of one line of text to ``width`` pixels."""
    words, lines, line = _ascii(text).split(" "), [], ""
    for word in words:
        candidate = word if not line else f"{line} {word}"
        if line and text_width(candidate, scale, thickness) > width:
            lines.append(line)
            line = word
        else:
            line = candidate
    lines.append(line)
    return [_fit(t, width, scale, thickness) for t in lines]


def _line(image, p, q, colour, thickness) -> None:
    cv2.line(image, _pt(p), _pt(q), colour, int(thickness), cv2.LINE_AA, _SHIFT)


def _grasp_lines(
    image: np.ndarray, rect, colour: Colour, thickness: int, halo: Colour | None
) -> None:
    """Draw one rectangle in place: jaw plates (p1-p2, p3-p0) thick, opening edges thin."""
    p = to_corners(np.asarray(rect, np.float64).reshape(1, 5))[0]
    thin = max(1, thickness // 3)
    centre = p.mean(axis=0)
    radius = max(2, thickness)
    layers = ([(halo, 2)] if halo is not None else []) + [(colour, 0)]
    for col, extra in layers:
        for a, b in ((0, 1), (2, 3)):  # along the opening direction: the path the jaws close on
            _line(image, p[a], p[b], col, thin + extra)
        for a, b in ((1, 2), (3, 0)):  # the two jaw plates, at +-w/2 along the opening
            _line(image, p[a], p[b], col, thickness + extra)
        cv2.circle(
            image,
            _pt(centre),
            radius * (1 << _SHIFT),
            col,
            -1 if not extra else extra,
            cv2.LINE_AA,
            _SHIFT,
        )


def draw_grasp(
    image: np.ndarray,
    rect,
    colour: Colour = GREEN,
    thickness: int = 3,
    halo: Colour | None = None,
) -> np.ndarray:
    """A copy of ``image`` with one grasp rectangle drawn on it.

    The two jaw plates (the edges of length ``h`` at +-w/2 along the opening
    direction: p1-p2 and p3-p0 of ``to_corners``) are drawn ``thickness``
    pixels wide, the two edges along the opening (p0-p1, p2-p3, length ``w``)
    a third of that, and the centre as a filled dot.

    Args:
        image: (H, W, 3) uint8.
        rect: (5,) ``[x, y, theta, w, h]`` in the image's pixels.
        halo: a colour drawn under the lines, 2 px wider (legibility on busy images).
    """
    out = np.ascontiguousarray(image, dtype=np.uint8).copy()
    _grasp_lines(out, rect, colour, thickness, halo)
    return out


def _contours(mask: np.ndarray) -> list[np.ndarray]:
    found, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    return list(found)


def _outline(image: np.ndarray, mask: np.ndarray, colour: Colour, thickness: int) -> None:
    cv2.drawContours(image, _contours(mask), -1, colour, int(thickness), cv2.LINE_8)


def chosen_outline(image: np.ndarray, mask: np.ndarray, thickness: int) -> None:
    """The chosen candidate, in place: its contour white, ``thickness`` px, on a black rim 2 px
    wider. No fill: the object keeps its own colours, and white on black shows on every colour
    an object can have (a tint of one colour vanishes on an object of that colour)."""
    contours = _contours(mask)
    cv2.drawContours(image, contours, -1, BLACK, int(thickness) + 2, cv2.LINE_8)
    cv2.drawContours(image, contours, -1, WHITE, int(thickness), cv2.LINE_8)


def _dashed_outline(
    image: np.ndarray,
    mask: np.ndarray,
    colour: Colour,
    thickness: int,
    dash: int = 8,
    rim: Colour | None = None,
) -> None:
    """Dashes of ``colour`` along the mask's contour, each on a ``rim`` 2 px wider when given."""
    layers = ([(rim, int(thickness) + 2)] if rim is not None else []) + [(colour, int(thickness))]
    for contour in _contours(mask):
        pts = contour.reshape(-1, 2)
        segments = [pts[i : i + dash + 1].reshape(-1, 1, 2) for i in range(0, len(pts), 2 * dash)]
        segments = [seg for seg in segments if len(seg) > 1]
        for col, width in layers:
            cv2.polylines(image, segments, False, col, width, cv2.LINE_8)


def _label_anchor(mask: np.ndarray) -> tuple[float, float, float] | None:
    """Where a mask's label goes: (x of the pixel farthest from the border, top row, bottom row)."""
    if not mask.any():
        return None
    dist = cv2.distanceTransform(np.pad(mask.astype(np.uint8), 1), cv2.DIST_L2, 3)[1:-1, 1:-1]
    _, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
    rows = np.flatnonzero(mask.any(axis=1))
    return float(x), float(rows[0]), float(rows[-1])


def _as_masks(candidates, shape: tuple[int, int]) -> list[np.ndarray]:
    if candidates is None:
        return []
    masks = [np.asarray(m, bool) for m in candidates]
    for m in masks:
        if m.shape != shape:
            raise ValueError(f"candidate mask of shape {m.shape} on an image of shape {shape}")
    return masks


# ---- the robot overlay -------------------------------------------------------------------------


def overlay_scale(height: int, width: int) -> int:
    """Frame -> overlay scale: a frame with a long side under 640 px enlarged by the whole factor
    that reaches 640 (pixel for pixel), any other at its own size (never reduced)."""
    long_side = max(height, width)
    return max(1, math.ceil(640 / long_side)) if long_side < 640 else 1


def grasp_overlay(
    rgb: np.ndarray,
    mask: np.ndarray | None = None,
    grasp=None,
    candidates=None,
    scale: int | None = None,
) -> np.ndarray:
    """The camera frame with the decision drawn on it, at the frame's full resolution: a small
    frame is enlarged by a whole factor first (:func:`overlay_scale`), so the lines are drawn
    finer than its pixels; frame pixel ``(x, y)`` covers overlay pixels ``[x * s, (x + 1) * s)``.

    Args:
        rgb: (H, W, 3) uint8.
        mask: (H, W) bool, the chosen candidate: its contour white on a black rim (no tint, which
            vanishes on an object of the tint's colour).
        grasp: (5,) rectangle to command, frame pixels (green on a black rim, jaw plates thick), or None.
        candidates: (N, H, W) bool or a list of masks: every candidate, outlined thin.
        scale: a whole enlargement factor (default :func:`overlay_scale`; 1: the frame's size).

    Returns:
        (H * s, W * s, 3) uint8, a new image.
    """
    frame = np.ascontiguousarray(rgb, dtype=np.uint8)
    h, w = frame.shape[:2]
    s = overlay_scale(h, w) if scale is None else int(scale)
    if s < 1:
        raise ValueError(f"scale={scale}: a whole factor >= 1")
    out = cv2.resize(frame, (w * s, h * s), interpolation=cv2.INTER_NEAREST) if s > 1 else frame.copy()
    thick = max(1, round(max(h, w) * s / 480))
    masks = _as_masks(candidates, (h, w))
    for m, colour in zip(masks, palette(len(masks))):
        _outline(out, _resize_mask(m, (w * s, h * s)), colour, thick)
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != (h, w):
            raise ValueError(f"mask of shape {mask.shape} on an image of shape {(h, w)}")
        chosen_outline(out, _resize_mask(mask, (w * s, h * s)), thick + 1)
    if grasp is not None:
        _grasp_lines(out, _scale_rects(grasp, s)[0], GREEN, 2 * thick + 1, BLACK)
    return out


# ---- the episode figure ------------------------------------------------------------------------


def display_scale(height: int, width: int) -> float:
    """Frame -> figure scale: small frames enlarged to a long side of >= 640 px, huge ones reduced to 960."""
    long_side = max(height, width)
    if long_side < 640:
        return float(math.ceil(640 / long_side))
    if long_side > 960:
        return 960 / long_side
    return 1.0


def query_to_figure(x: float, y: float, scale: float) -> tuple[float, float]:
    """Where the query pixel (x, y) lies in an :func:`episode_figure` drawn at ``scale``."""
    return PAD + (x + 0.5) * scale - 0.5, PAD + TITLE_H + LABEL_H + (y + 0.5) * scale - 0.5


def _scale_rects(rects: np.ndarray, s: float) -> np.ndarray:
    r = np.array(rects, np.float64).reshape(-1, 5)
    r[:, 0:2] = (r[:, 0:2] + 0.5) * s - 0.5
    r[:, 3:5] *= s
    return r


def _resize_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)


def _support_tile(rgb: np.ndarray, mask: np.ndarray, side: int) -> np.ndarray:
    """A square tile: the support's box with a margin, outside the mask dimmed, the mask outlined."""
    tile = np.full((side, side, 3), 60, np.uint8)
    mask = np.asarray(mask, bool)
    if not mask.any():
        put_text(tile, "empty mask", (8, side // 2), 0.4, MUTED)
        return tile
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    margin = int(0.2 * max(y1 - y0, x1 - x0)) + 2
    h, w = mask.shape
    y0, y1, x0, x1 = (
        max(0, y0 - margin),
        min(h, y1 + margin),
        max(0, x0 - margin),
        min(w, x1 + margin),
    )
    crop = rgb[y0:y1, x0:x1].astype(np.float32)
    m = mask[y0:y1, x0:x1]
    crop[~m] *= 0.3
    ch, cw = m.shape
    f = (side - 4) / max(ch, cw)
    size = (max(1, round(cw * f)), max(1, round(ch * f)))
    crop = cv2.resize(
        crop.astype(np.uint8), size, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    )
    m = _resize_mask(m, size)
    chosen_outline(crop, m, 1)  # the example the classifier matched: drawn as the chosen
    oy, ox = (side - size[1]) // 2, (side - size[0]) // 2
    tile[oy : oy + size[1], ox : ox + size[0]] = crop
    return tile


def _heat_panel(heatmap: np.ndarray | None, query: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The heatmap coloured (JET) over the query in grey, smoothed and posterised: context only."""
    pw, ph = size
    gray = cv2.GaussianBlur(cv2.cvtColor(query, cv2.COLOR_RGB2GRAY), (0, 0), 1.0)
    gray = cv2.resize((gray // 16) * 16 + 8, (pw, ph), interpolation=cv2.INTER_NEAREST)
    gray = cv2.cvtColor(gray, cv2.COLOR_GRAY2RGB)
    if heatmap is None:
        panel = (gray.astype(np.float32) * 0.35).astype(np.uint8)
        put_text(panel, "no heatmap: no candidate chosen", (12, ph // 2), 0.55, TEXT, 1, BLACK)
        return panel
    heat = np.asarray(heatmap)
    if heat.dtype != np.uint8:
        heat = np.clip(np.asarray(heat, np.float32) * 255, 0, 255).astype(np.uint8)
    heat = cv2.resize(heat, (pw, ph), interpolation=cv2.INTER_LINEAR)
    coloured = cv2.cvtColor(cv2.applyColorMap(heat, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)
    return cv2.addWeighted(coloured, 0.7, gray, 0.3, 0)


def episode_figure(
    query_rgb: np.ndarray,
    candidate_masks: Sequence[np.ndarray],
    chosen: int,
    heatmap: np.ndarray | None,
    supports: Sequence[tuple[np.ndarray, np.ndarray]],
    pred_grasp=None,
    gt_grasps=None,
    gt_mask: np.ndarray | None = None,
    title: str = "",
    lines: Sequence[str] = (),
    *,
    candidate_labels: Sequence[str] | None = None,
    support_labels: Sequence[str] | None = None,
    scale: float | None = None,
    seed: int = 0,
    gt_scores=None,
) -> np.ndarray:
    """One episode as a single PNG-ready picture.

    Layout, top to bottom: the title; two panels side by side, (left) the
    query with every candidate outlined in its own colour and numbered, the
    chosen one outlined white on a black rim (no fill: the object keeps its
    colours), the ground-truth mask dashed yellow and the predicted grasp green,
    (right) the chosen candidate's heatmap H_q (JET colour map over the grey
    query) with the best of the target's ground-truth grasps (at most
    ``MAX_GT_GRASPS``, thin yellow) and the predicted grasp; the support tiles
    (masked crops, their mask outlined) with their full keys; the text lines.

    Args:
        query_rgb: (H, W, 3) uint8.
        candidate_masks: the query's candidates, (H, W) bool each.
        chosen: index into ``candidate_masks``, -1 when none was chosen.
        heatmap: (h, w) uint8 (255 = 1) of the chosen candidate, any size of the frame's aspect.
        supports: (rgb, mask) of each support.
        pred_grasp: (5,) frame-pixel rectangle or None.
        gt_grasps: (N, 5) frame-pixel rectangles of the target's instances.
        gt_mask: (H, W) bool, the target class's ground-truth mask.
        title, lines: text drawn above and below (wrapped to the figure's width).
        candidate_labels: text beside each candidate (default ``#i``).
        support_labels: caption under each support tile (broken over up to ``CAPTION_LINES`` lines).
        scale: frame -> figure scale (default :func:`display_scale`).
        seed: seed of the ground-truth grasps' order where their scores tie (or are not given).
        gt_scores: (N,) scores of ``gt_grasps`` (higher is better): which are drawn
            (:func:`best_grasps`).

    Returns:
        (H', W', 3) uint8 with W' = 3 * PAD + 2 * round(W * scale).
    """
    query = np.ascontiguousarray(query_rgb, dtype=np.uint8)
    h, w = query.shape[:2]
    masks = _as_masks(candidate_masks, (h, w))
    if not -1 <= chosen < len(masks):
        raise ValueError(f"chosen={chosen} but {len(masks)} candidates")
    s = float(scale) if scale is not None else display_scale(h, w)
    pw, ph = max(1, round(w * s)), max(1, round(h * s))
    if float(s).is_integer():
        interp = cv2.INTER_NEAREST  # pixel-true enlargement (and it compresses well)
    else:
        interp = cv2.INTER_LINEAR if s > 1 else cv2.INTER_AREA
    big = cv2.resize(query, (pw, ph), interpolation=interp)
    thick = max(1, round(max(pw, ph) / 480))
    labels = (
        list(candidate_labels)
        if candidate_labels is not None
        else [f"#{i}" for i in range(len(masks))]
    )
    left = _segmentation_panel(big, masks, chosen, gt_mask, pred_grasp, labels, s, thick)
    gt = np.zeros((0, 5)) if gt_grasps is None else np.asarray(gt_grasps, np.float64).reshape(-1, 5)
    shown = gt[np.sort(best_grasps(gt, gt_scores, MAX_GT_GRASPS, seed))]  # drawn in their given order
    right = _grasp_panel(heatmap, query, (pw, ph), shown, pred_grasp, s, thick)

    width = 3 * PAD + 2 * pw
    k = len(supports)
    tile = int(min(TILE, (width - PAD * (k + 1)) // max(k, 1))) if k else 0
    captions = (
        list(support_labels) if support_labels is not None else [f"support {i + 1}" for i in range(k)]
    )
    captions = [break_text(c, tile, CAPTION_SCALE) for c in captions[:k]]
    caption_h = CAPTION_STEP * max((len(c) for c in captions), default=1) + 6
    support_h = (LABEL_H + tile + caption_h + PAD) if k else 0
    wrapped = [part for line in lines for part in wrap_text(line, width - 2 * PAD, 0.48)]
    text_h = 22 * len(wrapped) + (PAD if wrapped else 0)
    height = PAD + TITLE_H + LABEL_H + ph + PAD + support_h + text_h + PAD

    fig = np.full((height, width, 3), BACKGROUND, np.uint8)
    put_text(fig, _fit(title, width - 2 * PAD, 0.62, 2), (PAD, PAD + 21), 0.62, TEXT, 2)
    top = PAD + TITLE_H
    n_cand = f"{len(masks)} candidate{'s' if len(masks) != 1 else ''}"
    caption = _first_fitting(
        [f"query: {n_cand}, chosen white, ground truth dashed yellow", f"{n_cand}; chosen white, truth dashed"], pw
    )
    put_text(fig, caption, (PAD, top + 14), 0.45, MUTED)
    count = f"the {len(shown)} best of {len(gt)}" if len(gt) > len(shown) else f"all {len(gt)}"
    caption = _first_fitting(
        [f"heatmap H_q of the chosen; grasps: predicted, ground truth ({count})", f"H_q; grasps: predicted, truth ({count})"], pw
    )
    put_text(fig, caption, (2 * PAD + pw, top + 14), 0.45, MUTED)
    top += LABEL_H
    fig[top : top + ph, PAD : PAD + pw] = left
    fig[top : top + ph, 2 * PAD + pw : 2 * PAD + 2 * pw] = right
    top += ph + PAD
    if k:
        _support_row(fig, top, supports, captions, tile)
        top += LABEL_H + tile + caption_h + PAD
    for i, line in enumerate(wrapped):
        put_text(fig, line, (PAD, top + 16 + 22 * i), 0.48, TEXT)
    return fig


def _first_fitting(texts: Sequence[str], width: int, scale: float = 0.45) -> str:
    """The first of ``texts`` (longest first) that fits ``width`` pixels, else the last one cut."""
    for text in texts:
        if text_width(text, scale) <= width:
            return _ascii(text)
    return _fit(texts[-1], width, scale)


def best_grasps(rects: np.ndarray, scores=None, n: int = MAX_GT_GRASPS, seed: int = 0) -> np.ndarray:
    """Indices of at most ``n`` rectangles to draw: the best-scored first, skipping one whose
    centre lies within a quarter of its opening of one already taken (GraspNet labels many near
    copies of each grasp), then the skipped ones by score if fewer than ``n`` remain.

    Args:
        rects: (N, 5) ``[x, y, theta, w, h]``.
        scores: (N,) higher is better, or None (all equal).
        seed: the order among equal scores (a seeded shuffle).
    """
    rects = np.asarray(rects, np.float64).reshape(-1, 5)
    if not len(rects):
        return np.zeros(0, np.int64)
    scores = np.zeros(len(rects)) if scores is None else np.asarray(scores, np.float64).reshape(-1)
    if len(scores) != len(rects):
        raise ValueError(f"{len(scores)} scores for {len(rects)} rectangles")
    shuffled = np.random.default_rng(seed).permutation(len(rects))
    order = shuffled[np.argsort(-scores[shuffled], kind="stable")]
    taken: list[int] = []
    for i in order:
        if len(taken) == n:
            break
        near = np.hypot(*(rects[taken, :2] - rects[i, :2]).T) < max(2.0, rects[i, 3] / 4)
        if not near.any():
            taken.append(int(i))
    taken += [int(i) for i in order if i not in taken][: n - len(taken)]
    return np.asarray(taken, np.int64)


def _segmentation_panel(
    big: np.ndarray, masks: list[np.ndarray], chosen: int, gt_mask, pred_grasp, labels: list[str],
    s: float, thick: int,
) -> np.ndarray:  # fmt: skip
    """The left panel: every candidate outlined and numbered, the chosen outlined white on black,
    the ground truth dashed yellow, the predicted grasp."""
    ph, pw = big.shape[:2]
    left = big.copy()
    colours = palette(len(masks))
    scaled = [_resize_mask(m, (pw, ph)) for m in masks]
    for i, m in enumerate(scaled):
        if i != chosen:
            _outline(left, m, colours[i], thick)
    if gt_mask is not None:  # under the chosen: where they coincide, the chosen's white shows
        gt = _resize_mask(np.asarray(gt_mask, bool), (pw, ph))
        _dashed_outline(left, gt, YELLOW, thick + 1, rim=BLACK)
    if chosen >= 0:
        chosen_outline(left, scaled[chosen], thick + 1)
    if gt_mask is not None and chosen >= 0:  # the dashes again, thin, inside the chosen's line
        _dashed_outline(left, gt, YELLOW, thick)
    if pred_grasp is not None:  # under the labels: the right panel shows it unobstructed
        _grasp_lines(left, _scale_rects(pred_grasp, s)[0], GREEN, 2 * thick + 1, BLACK)
    for i, (x, y) in label_positions(masks, labels, chosen, s, (pw, ph)).items():
        _tag(left, labels[i], x, y, WHITE if i == chosen else colours[i])
    return left


LABEL_SCALE = 0.42  # candidate labels' text scale
_LABEL_GAP = 3  # pixels kept between two labels' boxes


def _label_box(text: str, x: float, y: float) -> tuple[float, float, float, float]:
    """The box ``_tag`` fills for ``text`` with its baseline at (x, y): (x0, y0, x1, y1)."""
    (tw, th), base = cv2.getTextSize(_ascii(text), FONT, LABEL_SCALE, 1)
    return x - 2, y - th - 2, x + tw + 1, y + base - 1


def label_positions(
    masks: list[np.ndarray], labels: list[str], chosen: int, s: float, size: tuple[int, int]
) -> dict[int, tuple[float, float]]:
    """Where each candidate's label goes in a panel of ``size`` (w, h) drawn at scale ``s``:
    candidate index -> (x, baseline y). Just above its mask, else just below, else the nearest
    free place further up or down (and sideways); no two labels' boxes overlap while any free
    place is left in the panel. The chosen's label is placed first, then the others by index;
    a candidate with an empty label gets none."""
    pw, ph = size
    placed: dict[int, tuple[float, float]] = {}
    boxes: list[tuple[float, float, float, float]] = []

    def clash(box) -> float:
        out = 0.0 if box[0] >= 0 and box[1] >= 0 and box[2] <= pw and box[3] <= ph else 1e9
        for b in boxes:
            dx = min(box[2], b[2]) - max(box[0], b[0]) + _LABEL_GAP
            dy = min(box[3], b[3]) - max(box[1], b[1]) + _LABEL_GAP
            if dx > 0 and dy > 0:
                out += dx * dy
        return out

    order = sorted(range(len(masks)), key=lambda i: (i != chosen, i))
    for i in order:
        anchor = _label_anchor(masks[i]) if i < len(labels) and labels[i] else None
        if anchor is None:
            continue
        x0, y0, x1, y1 = _label_box(labels[i], 0, 0)
        tw, th = x1 - x0, y1 - y0
        cx = (anchor[0] + 0.5) * s - tw / 2
        above, below = anchor[1] * s - 5, (anchor[2] + 1) * s + th
        trials = []
        for step in range(0, int(ph // (th + _LABEL_GAP)) + 2):
            dy = step * (th + _LABEL_GAP)
            for shift in (0.0, -0.6 * tw, 0.6 * tw, -1.2 * tw, 1.2 * tw):
                trials += [(cx + shift, above - dy), (cx + shift, below + dy)]
        best, best_cost = None, math.inf
        for x, y in trials:
            x = min(max(2.0, x), pw - tw + 1)
            y = min(max(th - 1.0, y), ph - 1.0)
            cost = clash(_label_box(labels[i], x, y))
            if cost < best_cost:
                best, best_cost = (x, y), cost
                if cost == 0:
                    break
        placed[i] = best
        boxes.append(_label_box(labels[i], *best))
    return placed


def _grasp_panel(
    heatmap, query: np.ndarray, size: tuple[int, int], gt: np.ndarray, pred_grasp, s: float, thick: int
) -> np.ndarray:
    """The right panel: the heatmap over the grey query, the ground-truth grasps given (thin
    yellow on a black rim) and the predicted grasp."""
    right = _heat_panel(heatmap, query, size)
    for rect in _scale_rects(gt, s):
        _grasp_lines(right, rect, YELLOW, thick, BLACK)
    if pred_grasp is not None:
        _grasp_lines(right, _scale_rects(pred_grasp, s)[0], GREEN, 2 * thick + 1, BLACK)
    return right


CAPTION_SCALE = 0.38  # support captions' text scale
CAPTION_STEP = 14  # pixels between their lines


def break_text(text: str, width: int, scale: float = CAPTION_SCALE, max_lines: int = CAPTION_LINES) -> list[str]:
    """``text`` broken into lines of at most ``width`` pixels, after a '/', '#' or space where it
    can (a key ``scene_0004/kinect/0001#3`` keeps its parts whole), else inside a part; only a
    text that needs more than ``max_lines`` lines is cut ('..' at the start of the last)."""
    text = _ascii(text)
    parts = [p for p in re.split(r"(?<=[/# ])", text) if p]
    lines, line = [], ""
    for part in parts:
        while part:
            if text_width(line + part, scale) <= width:
                line, part = line + part, ""
            elif line:
                lines.append(line)
                line = ""
            else:  # a part wider than a line alone: as many characters as fit
                n = 1
                while n < len(part) and text_width(part[: n + 1], scale) <= width:
                    n += 1
                lines.append(part[:n])
                part = part[n:]
    if line or not lines:
        lines.append(line)
    if len(lines) > max_lines:
        lines = lines[: max_lines - 1] + [_fit("".join(lines[max_lines - 1 :]), width, scale, keep_end=True)]
    return lines


def _support_row(fig: np.ndarray, top: int, supports, captions: list[list[str]], tile: int) -> None:
    """The support tiles (masked crops) with their captions (lines each), drawn into ``fig`` from row ``top``."""
    k = len(supports)
    put_text(fig, f"{k} support{'s' if k != 1 else ''} (masked crops)", (PAD, top + 14), 0.45, MUTED)
    top += LABEL_H
    for i, (srgb, smask) in enumerate(supports):
        x = PAD + i * (tile + PAD)
        fig[top : top + tile, x : x + tile] = _support_tile(np.asarray(srgb, np.uint8), smask, tile)
        for j, line in enumerate(captions[i] if i < len(captions) else []):
            put_text(fig, line, (x, top + tile + 15 + CAPTION_STEP * j), CAPTION_SCALE, MUTED)


# ---- charts ------------------------------------------------------------------------------------


def _rotated_text(text: str, scale: float, colour: Colour, background: Colour) -> np.ndarray:
    """Text rendered on its own strip and turned 90 degrees counter-clockwise (reads bottom-up)."""
    text = _ascii(text)
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    strip = np.full((th + base + 4, tw + 4, 3), background, np.uint8)
    cv2.putText(strip, text, (2, th + 2), FONT, scale, colour, 1, cv2.LINE_AA)
    return np.ascontiguousarray(np.rot90(strip))


def bar_chart(
    labels: Sequence[str],
    values,
    title: str,
    width: int | None = None,
    height: int = 300,
    legend: Sequence[str] | None = None,
    mean_line: bool = True,
) -> np.ndarray:
    """Bars of fractions in [0, 1] with their percentage written above, on a 0-100 % axis.

    Args:
        labels: one per group (a class); long ones are written vertically.
        values: (n,) or (n, m) fractions, NaN = no value ("n/a"); m series per group.
        title: drawn at the top.
        width: pixels (default: 64 px + 22 px or more a group, at least 360 and the title's width).
        legend: names of the m series.
        mean_line: with one series, the mean of the finite values as a dashed red line.

    Returns:
        (height, width, 3) uint8, white background.
    """
    vals = np.asarray(values, np.float64)
    if vals.ndim == 1:
        vals = vals[:, None]
    n, m = vals.shape
    if len(labels) != n:
        raise ValueError(f"{len(labels)} labels for {n} values")
    slot = max(22, 14 * m + 10)
    if width is None:
        width = max(360, 64 + slot * n, text_width(title, 0.55) + 20)
    white, ink, grid = (255, 255, 255), (40, 40, 40), (225, 225, 225)
    img = np.full((height, width, 3), white, np.uint8)
    left, right, top = 44, 12, 54 if legend else 36
    slot = (width - left - right) / max(n, 1)
    horizontal = all(text_width(str(t), 0.4) <= slot - 2 for t in labels)
    label_h = (
        18
        if horizontal
        else min(height // 3, 8 + max((text_width(str(t), 0.4) for t in labels), default=0))
    )
    bottom = height - label_h - 6
    put_text(img, _fit(title, width - 16, 0.55, 1), (8, 20), 0.55, ink, 1)
    if legend:
        x = 8
        for name, colour in zip(legend, SERIES):
            cv2.rectangle(img, (x, 27), (x + 10, 37), colour, -1)
            put_text(img, name, (x + 14, 37), 0.4, ink)
            x += 24 + text_width(name, 0.4)
    for frac in (0, 0.25, 0.5, 0.75, 1.0):
        y = round(bottom - frac * (bottom - top))
        cv2.line(img, (left, y), (width - right, y), grid if frac else ink, 1)
        put_text(
            img,
            f"{100 * frac:.0f}",
            (left - 6 - text_width(f"{100 * frac:.0f}", 0.38), y + 4),
            0.38,
            ink,
        )
    bar_w = max(2.0, (slot - 6) / m)
    for i in range(n):
        x0 = left + i * slot + (slot - bar_w * m) / 2
        for j in range(m):
            v = vals[i, j]
            xa, xb = round(x0 + j * bar_w), round(x0 + (j + 1) * bar_w) - 1
            colour = SERIES[j % len(SERIES)] if m > 1 else BAR
            if not math.isfinite(v):
                put_text(img, "n/a", (xa, bottom - 4), 0.32, MUTED)
                continue
            y = round(bottom - min(max(v, 0.0), 1.0) * (bottom - top))
            cv2.rectangle(img, (xa, y), (xb, bottom), colour, -1)
            label = f"{100 * v:.0f}"
            put_text(
                img,
                label,
                (round((xa + xb) / 2 - text_width(label, 0.34) / 2), max(top - 2, y - 3)),
                0.34,
                ink,
            )
        name = _ascii(str(labels[i]))
        cx = left + (i + 0.5) * slot
        if horizontal:
            put_text(img, name, (round(cx - text_width(name, 0.4) / 2), bottom + 15), 0.4, ink)
        else:
            strip = _rotated_text(_fit(name, label_h - 6, 0.4), 0.4, ink, white)
            sh, sw = strip.shape[:2]
            xa = int(min(max(0, round(cx - sw / 2)), width - sw))
            sh = min(sh, height - bottom - 4)
            img[bottom + 4 : bottom + 4 + sh, xa : xa + sw] = strip[:sh]
    finite = vals[np.isfinite(vals)]
    if mean_line and m == 1 and finite.size:
        y = round(bottom - min(max(float(finite.mean()), 0.0), 1.0) * (bottom - top))
        for x in range(left, width - right, 10):
            cv2.line(img, (x, y), (min(x + 5, width - right), y), (219, 68, 55), 1)
        text = f"mean {100 * finite.mean():.1f}"
        tx, ty = width - right - text_width(text, 0.4) - 2, max(top + 10, y - 4)
        cv2.rectangle(img, (tx - 2, ty - 11), (tx + text_width(text, 0.4) + 1, ty + 3), white, -1)
        put_text(img, text, (tx, ty), 0.4, (219, 68, 55))
    return img
