"""The 2-D parts of a video frame: panel title bars and the score strip under the panels.

Text is drawn from glyph bitmaps of matplotlib's FreeType wrapper (:class:`Font`), cached, so a
frame costs a few array blends. The strip (:class:`Strip`) plots every panel's per-second
naturalness (the ``timeline`` of :func:`sim.plausibility.score`) once with matplotlib, with and
without the lines; a frame shows the lines up to its own time, a cursor and the clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BACKGROUND = (0.09, 0.10, 0.12)
TEXT_RGB = (0.93, 0.93, 0.93)
DIM_RGB = (0.62, 0.64, 0.68)


def to_u8(rgb) -> np.ndarray:
    return (np.asarray(rgb, dtype=np.float32) * 255).round().astype(np.uint8)


class Font:
    """Text bitmaps: glyphs rasterised once and cached, a string composed from them (no
    kerning: labels do not need it); alpha in [0, 1]."""

    def __init__(self, px: int, bold: bool = True):
        from matplotlib import font_manager, ft2font

        path = font_manager.findfont(
            font_manager.FontProperties(family="DejaVu Sans", weight="bold" if bold else "normal")
        )
        self._face = ft2font.FT2Font(path)
        self._face.set_size(px, 72)  # at 72 dpi one point is one pixel
        upem = self._face.units_per_EM
        self.ascent = math.ceil(self._face.ascender * px / upem)
        self.height = self.ascent + math.ceil(-self._face.descender * px / upem)
        self._glyphs: dict[str, tuple[np.ndarray, int, int, int]] = {}
        self._strings: dict[str, np.ndarray] = {}

    def _glyph(self, ch: str) -> tuple[np.ndarray, int, int, int]:
        if ch not in self._glyphs:
            face = self._face
            face.set_text(ch, 0.0)
            face.draw_glyphs_to_bitmap(antialiased=True)
            img = np.asarray(face.get_image(), dtype=np.float32) / 255.0
            top = self.ascent - (img.shape[0] - round(face.get_descent() / 64))
            glyph = face.load_char(ord(ch))
            left = round(glyph.horiBearingX / 64)
            self._glyphs[ch] = (img, top, left, round(glyph.horiAdvance / 64))
        return self._glyphs[ch]

    def width(self, text: str) -> int:
        return sum(self._glyph(ch)[3] for ch in text)

    def bitmap(self, text: str) -> np.ndarray:
        """The alpha of ``text``, ``(height, width)``; cached (labels repeat frame after
        frame)."""
        if text in self._strings:
            return self._strings[text]
        out = np.zeros((self.height, max(self.width(text), 1) + 2), dtype=np.float32)
        x = 1
        for ch in text:
            img, top, left, advance = self._glyph(ch)
            h, w = img.shape
            y0, x0 = max(top, 0), max(x + left, 0)
            y1, x1 = min(top + h, out.shape[0]), min(x + left + w, out.shape[1])
            if y1 > y0 and x1 > x0:
                sub = img[y0 - top : y1 - top, x0 - x - left : x1 - x - left]
                np.maximum(out[y0:y1, x0:x1], sub, out=out[y0:y1, x0:x1])
            x += advance
        self._strings[text] = out
        return out


def blit(frame: np.ndarray, alpha: np.ndarray, x: int, y: int, rgb) -> None:
    """Draw text ``alpha`` in colour ``rgb`` (0-1) with its top-left corner at ``(x, y)``,
    clipped to the frame."""
    H, W = frame.shape[:2]
    y0, x0 = max(y, 0), max(x, 0)
    y1, x1 = min(y + alpha.shape[0], H), min(x + alpha.shape[1], W)
    if y1 <= y0 or x1 <= x0:
        return
    a = alpha[y0 - y : y1 - y, x0 - x : x1 - x, None]
    region = frame[y0:y1, x0:x1].astype(np.float32)
    region += (np.asarray(rgb, dtype=np.float32) * 255.0 - region) * a
    frame[y0:y1, x0:x1] = region.astype(np.uint8)


def fit_text(font: Font, text: str, width: int) -> str:
    """``text``, cut with an ellipsis to at most ``width`` pixels."""
    if font.width(text) <= width:
        return text
    while text and font.width(text + "…") > width:
        text = text[:-1]
    return text + "…"


# ---------------------------------------------------------------------- title bars


@dataclass(frozen=True)
class Title:
    """A panel's title bar: ``name`` (method) in the panel's colour, ``detail`` (skeleton) dim,
    and on the right a per-second value."""

    name: str
    detail: str
    rgb: tuple[float, float, float]


def draw_title(frame: np.ndarray, font: Font, title: Title, right: str, x: int, y: int,
               width: int, height: int, active: bool) -> None:  # fmt: skip
    """The bar at ``(x, y)``, ``width x height``: an underline in the panel's colour (grey while
    ``active`` is false: the observed part), the name, the skeleton, and ``right``."""
    rgb = title.rgb if active else DIM_RGB
    frame[y : y + height - 2, x : x + width] = to_u8(BACKGROUND)
    frame[y + height - 2 : y + height, x : x + width] = to_u8(rgb)
    pad = max(3, height // 5)
    ty = y + (height - 2 - font.height) // 2
    right_w = font.width(right)
    room = width - 3 * pad - right_w
    name = fit_text(font, title.name, room)
    blit(frame, font.bitmap(name), x + pad, ty, rgb)
    used = font.width(name) + pad
    detail = fit_text(font, f"· {title.detail}", room - used)
    if detail != "…":
        blit(frame, font.bitmap(detail), x + pad + used, ty, DIM_RGB)
    blit(frame, font.bitmap(right), x + width - pad - right_w, ty, TEXT_RGB)


# ---------------------------------------------------------------------- score strip


@dataclass(frozen=True)
class Line:
    """One panel's per-second score, second ``k`` of the forecast at ``scores[k]``."""

    scores: list[float]
    rgb: tuple[float, float, float]
    dashed: bool


class Strip:
    """The strip under the panels: the per-second naturalness of every panel over the
    forecast's ``seconds``, revealed up to the frame's time."""

    def __init__(self, width: int, height: int, seconds: float, lines: list[Line], font: Font,
                 note: str | None):  # fmt: skip
        self.width, self.height, self.seconds = width, height, max(seconds, 1e-6)
        self.font = font
        self.clock_w = min(font.width("forecast +00.0 s") + 8, width // 3)
        plot_w = width - self.clock_w
        empty, full, self._x0, self._x1 = _plot(plot_w, height, self.seconds, lines, note)
        self._empty, self._full = empty, full
        self._cols = np.arange(plot_w)

    def draw(self, frame: np.ndarray, y: int, clock: float) -> None:
        """The strip at row ``y``: the clock (``clock`` seconds from the first forecast frame)
        and the lines up to ``clock``."""
        plot = frame[y : y + self.height, self.clock_w :]
        if clock <= 0:
            plot[:] = self._empty
        else:
            cut = self._x0 + (self._x1 - self._x0) * min(clock / self.seconds, 1.0)
            shown = self._cols <= cut
            plot[:] = np.where(shown[None, :, None], self._full, self._empty)
            c = int(round(cut))
            if 0 <= c < plot.shape[1]:
                plot[:, c] = to_u8(TEXT_RGB)
        frame[y : y + self.height, : self.clock_w] = to_u8(BACKGROUND)
        phase = "observed" if clock < 0 else "forecast"
        rgb = DIM_RGB if clock < 0 else TEXT_RGB
        line_h = self.font.height
        top = y + max((self.height - 2 * line_h) // 2, 0)
        blit(frame, self.font.bitmap(phase), 4, top, rgb)
        blit(frame, self.font.bitmap(f"{clock:+.1f} s"), 4, top + line_h, rgb)


def _plot(width: int, height: int, seconds: float, lines: list[Line], note: str | None):
    """The plot, as ``(empty, full)`` images ``(height, width, 3)``, and the pixel columns of
    the forecast's start and end."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor=BACKGROUND)
    FigureCanvasAgg(fig)
    fs = max(5.0, height / 11)  # points: about a tenth of the strip
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_facecolor(BACKGROUND)
    ax.set_xlim(0, seconds)
    ax.set_ylim(-4, 108)
    ax.set_yticks([0, 50, 100])
    ax.tick_params(colors=DIM_RGB, labelsize=fs, length=2, pad=1)
    for spine in ax.spines.values():
        spine.set_color(DIM_RGB)
        spine.set_linewidth(0.6)
    ax.grid(axis="y", color=DIM_RGB, alpha=0.25, lw=0.5)
    ax.set_title("naturalness per second (0-100)" + (f" · {note}" if note else ""),
                 color=DIM_RGB, fontsize=fs, loc="left", pad=2)  # fmt: skip
    ax.set_xlabel("seconds of forecast", color=DIM_RGB, fontsize=fs, labelpad=1)
    # Margins from the labels' own extents, so the plot fills the strip.
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = ax.get_tightbbox(renderer)
    inner = ax.get_window_extent(renderer)
    left = (inner.x0 - box.x0 + 3) / width
    bottom = (inner.y0 - box.y0 + 2) / height
    top = (box.y1 - inner.y1 + 2) / height
    ax.set_position((left, bottom, 1.0 - left - 6 / width, 1.0 - bottom - top))
    empty = _pixels(fig, width, height)
    for line in lines:
        if not line.scores:
            continue
        t = np.arange(len(line.scores) + 1)
        y = [*line.scores, line.scores[-1]]
        ax.step(t, y, where="post", color=line.rgb, lw=1.4,
                ls=(0, (3, 2)) if line.dashed else "-")  # fmt: skip
    full = _pixels(fig, width, height)
    x0 = ax.transData.transform((0.0, 0.0))[0]
    x1 = ax.transData.transform((seconds, 0.0))[0]
    return empty, full, float(x0), float(x1)


def _pixels(fig, width: int, height: int) -> np.ndarray:
    """The figure drawn, ``(height, width, 3)`` (the canvas may round its size by a pixel)."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    out = np.empty((height, width, 3), dtype=np.uint8)
    out[:] = to_u8(BACKGROUND)
    h, w = min(height, rgba.shape[0]), min(width, rgba.shape[1])
    out[:h, :w] = rgba[:h, :w, :3]
    return out
