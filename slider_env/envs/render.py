"""Rendering of the slider-chain environments: RGB frames (PIL), ANSI lines, a matplotlib window.

``draw_frame(fd)`` draws one frame (uint8 [400, 640, 3], ~1-2 ms) from an env's
``frame_data()`` (a ``Frame``): the incline at its true angle with the N sliders as blocks, evenly spaced
(slider n at its index) and shifted along the incline by their displacement since reset,
magnified so that a displacement of D moves a block by one spacing; the springs and blocks are
coloured by tension (springs: T_i / b_i, blocks: the mean over their springs; blue compressed,
red stretched, white unstressed; b_i are the bounds of the observation, ``observations``). A ruler below
shows the centre-of-mass displacement x against the target (unjam: D; position: the window
[D - delta, D + delta]). Text: task, step, start state, theta, the step's 2A, jump, x, heat of the
step and in total, reward and rearrangements.

``ansi_line(fd)``: one line per half-cycle (or for the reset).

``HumanViewer``: a non-blocking matplotlib window showing the frames. It needs an interactive
matplotlib backend (a display); on a headless machine it raises ``DisplayUnavailableError`` with
a hint (use ``render_mode="rgb_array"`` or ``slider-chain render --out episode.gif``).

``require_plot_extra(render_mode)``: the envs' constructors call it; a mode that draws frames
("rgb_array", "human") without Pillow fails there with ``PlotExtraMissing``, one line naming
``pip install 'slider-chain[plot]'`` (not at the first ``render()``).

``write_animation(path, frames, fps)``: GIF (Pillow) or MP4 (needs imageio-ffmpeg or PyAV; without
them it writes a GIF next to the requested path and says so on stderr).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

WIDTH = 640
HEIGHT = 400
_FONT = None


@dataclass
class Frame:
    """What a frame shows (``frame_data()`` of the single and the vector env)."""

    step: int
    u: np.ndarray            # displacements of the sliders (x_n = n l0 + u_n + offset)
    offset: float
    theta: float
    p0: np.ndarray           # positions u + offset at reset (the blocks move by the difference)
    tensions: np.ndarray     # T_i
    bounds: np.ndarray       # the observation's tension bounds b_i (colour scale)
    params: object           # the episode's ChainParams
    task: object
    two_amp_max: float
    displacement: float
    jump: float
    heat: float
    heat_total: float
    two_amp: float
    rearrangements: int
    reward: float
    reset: bool              # no half-cycle since the reset
    start: tuple             # (bank, index)
    is_success: bool | None  # None for tasks without success
    quiescent: bool


class DisplayUnavailableError(RuntimeError):
    """render_mode='human' was requested where no interactive matplotlib backend is available."""


class PlotExtraMissing(gym.error.DependencyNotInstalled, ModuleNotFoundError):
    """A render mode that draws frames was asked for without the plot extra's packages (Pillow;
    matplotlib for "human"): Gymnasium's ``DependencyNotInstalled`` and a ``ModuleNotFoundError``
    naming the missing module (so the command line names the extra too)."""


def require_plot_extra(render_mode) -> None:
    """Raise ``PlotExtraMissing`` (one line naming ``pip install 'slider-chain[plot]'``) at an
    env's construction when ``render_mode`` draws frames ("rgb_array", "human") and Pillow is
    missing, instead of a bare ``ModuleNotFoundError`` at the first ``render()``."""
    if render_mode not in ("rgb_array", "human"):
        return
    try:
        import PIL.Image  # noqa: F401
        import PIL.ImageDraw  # noqa: F401
        import PIL.ImageFont  # noqa: F401
    except ImportError:
        raise PlotExtraMissing(f"render_mode={render_mode!r} needs Pillow, of the plot extra: "
                               "pip install 'slider-chain[plot]'", name="PIL") from None


def _font():
    global _FONT
    if _FONT is None:
        from PIL import ImageFont

        try:
            _FONT = ImageFont.load_default(size=13)
        except TypeError:  # Pillow < 10.1
            _FONT = ImageFont.load_default()
    return _FONT


def _colour(v: float) -> tuple:
    """[-1, 1] -> blue (compressed) / white / red (stretched); sqrt contrast for small tensions."""
    v = max(-1.0, min(1.0, float(v)))
    w = math.sqrt(abs(v))
    c = int(round(255 * (1.0 - w)))
    return (255, c, c) if v > 0 else (c, c, 255)


def draw_frame(fd) -> np.ndarray:
    from PIL import Image, ImageDraw

    p = fd.params
    n = p.n_sliders
    D = fd.task.target_distance
    img = Image.new("RGB", (WIDTH, HEIGHT), (255, 255, 255))
    d = ImageDraw.Draw(img)
    font = _font()
    ca, sa = p.cos_alpha, p.sin_alpha
    # the incline, from top-left (uphill) to bottom-right; s = distance along it in pixels
    x0, y0 = 20.0, 110.0
    length = min((WIDTH - 40) / ca, (HEIGHT - 190) / max(sa, 1e-9))

    def at(s, h=0.0):  # point at distance s along the incline, height h above it
        return (x0 + s * ca + h * sa, y0 + s * sa - h * ca)

    d.line([at(0.0), at(length)], fill=(90, 90, 90), width=2)
    spacing = length / (n + 2.5)
    mag = spacing / D  # a displacement of D moves a block by one spacing
    disp = (fd.u + fd.offset) - fd.p0
    ratio = np.clip(fd.tensions / fd.bounds, -1.0, 1.0)
    pos = spacing * (0.75 + np.arange(n)) + np.clip(mag * disp, -0.5 * spacing, 1.6 * spacing)
    bw, bh = 0.55 * spacing, min(14.0, 0.9 * spacing)
    # springs first (under the blocks)
    for i in range(n - 1):
        a = at(pos[i] + 0.5 * bw, 0.5 * bh)
        b = at(pos[i + 1] - 0.5 * bw, 0.5 * bh)
        d.line([a, b], fill=_colour(ratio[i]), width=3)
    for k in range(n):
        if k == 0:
            v = ratio[0]
        elif k == n - 1:
            v = ratio[-1]
        else:
            v = 0.5 * (ratio[k - 1] + ratio[k])
        s0, s1 = pos[k] - 0.5 * bw, pos[k] + 0.5 * bw
        d.polygon([at(s0), at(s1), at(s1, bh), at(s0, bh)], fill=_colour(v), outline=(40, 40, 40))
    # ruler of the centre-of-mass displacement
    rx0, rx1, ry = 40.0, WIDTH - 40.0, HEIGHT - 40.0
    xmax = 1.3 * D
    xmin = -0.1 * D

    def rx(x):
        return rx0 + (min(max(x, xmin), xmax) - xmin) / (xmax - xmin) * (rx1 - rx0)

    if fd.task.name == "position":
        d.rectangle([rx(D - fd.task.delta), ry - 7, rx(D + fd.task.delta), ry + 7], fill=(190, 235, 190))
    d.line([(rx0, ry), (rx1, ry)], fill=(0, 0, 0), width=1)
    for xv, lab in ((0.0, "0"), (D, f"D={D:g}")):
        d.line([(rx(xv), ry - 6), (rx(xv), ry + 6)], fill=(0, 0, 0), width=2)
        d.text((rx(xv) - 8, ry + 9), lab, fill=(0, 0, 0), font=font)
    mx = rx(fd.displacement)
    d.polygon([(mx, ry - 2), (mx - 6, ry - 14), (mx + 6, ry - 14)], fill=(200, 40, 40))
    d.text((rx0, ry - 32), f"centre of mass x = {fd.displacement:+.3f}", fill=(0, 0, 0), font=font)
    # text
    bank, idx = fd.start
    start = f"{bank}[{idx}]" if bank != "state" else "given state"
    lines = [
        f"SliderChain {fd.task.name}   step {fd.step}   start {start}   N={n}",
        f"theta = {fd.theta:+.5f}   2A = {fd.two_amp:.5f}   jump = {fd.jump:+.3f}   "
        f"rearrangements = {fd.rearrangements}",
        f"heat: step {fd.heat:.5f}   total {fd.heat_total:.5f}   reward {fd.reward:+.3f}"
        + ("" if fd.is_success is None else f"   success {fd.is_success}"),
    ]
    for k, line in enumerate(lines):
        d.text((10, 8 + 17 * k), line, fill=(0, 0, 0), font=font)
    d.text((10, 62), "springs and blocks: blue compressed, white unstressed, red stretched", fill=(90, 90, 90),
           font=font)
    return np.asarray(img, dtype=np.uint8)


def ansi_line(fd) -> str:
    bank, idx = fd.start
    if fd.reset:
        start = f"{bank}[{idx}]" if bank != "state" else "given state"
        return (f"{fd.step:4d} reset  start {start}  theta={fd.theta:+.6f}  "
                f"D={fd.task.target_distance:g} ({fd.task.name})")
    line = (f"{fd.step:4d} {'dil' if fd.theta > 0 else 'con'}  theta={fd.theta:+.6f}  2A={fd.two_amp:.6f}  "
            f"jump={fd.jump:+9.3f}  x={fd.displacement:+9.3f}  heat={fd.heat:.6f}  "
            f"total={fd.heat_total:.6f}  rearr={fd.rearrangements:4d}  r={fd.reward:+8.3f}"
            + ("  quiescent" if fd.quiescent else ""))
    if fd.is_success is not None and fd.is_success:
        line += "  success"
    return line


def _interactive(backend: str) -> bool:
    b = backend.lower()
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        names = {x.lower() for x in backend_registry.list_builtin(BackendFilter.INTERACTIVE)}
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        names = {x.lower() for x in rcsetup.interactive_bk}
    names -= {"webagg", "nbagg", "notebook"}
    return b in names


class HumanViewer:
    """A matplotlib window updated without blocking (``plt.pause``)."""

    def __init__(self, fps: float = 4.0):
        try:
            import matplotlib.pyplot as plt
        except ImportError:
            raise DisplayUnavailableError("render_mode='human' needs matplotlib, of the plot extra: "
                                          "pip install 'slider-chain[plot]'") from None
        backend = plt.get_backend()
        if not _interactive(backend):
            raise DisplayUnavailableError(
                f"render_mode='human' needs a display: matplotlib's backend {backend!r} cannot open "
                "a window (headless machine?). Use render_mode='rgb_array' (frames) or 'ansi' (text), "
                "or `slider-chain render --out episode.gif`.")
        self.plt = plt
        self.pause = 1.0 / float(fps)
        self.fig = None

    def show(self, frame: np.ndarray) -> None:
        plt = self.plt
        if self.fig is None or not plt.fignum_exists(self.fig.number):
            self.fig, ax = plt.subplots(figsize=(WIDTH / 100, HEIGHT / 100), dpi=100)
            ax.set_axis_off()
            self.fig.subplots_adjust(0, 0, 1, 1)
            self.im = ax.imshow(frame)
            plt.show(block=False)
        else:
            self.im.set_data(frame)
        self.fig.canvas.draw_idle()
        plt.pause(self.pause)

    def close(self) -> None:
        if self.fig is not None:
            self.plt.close(self.fig)
            self.fig = None


def _mp4_plugin():
    import importlib.util

    if importlib.util.find_spec("imageio_ffmpeg") is not None:
        return "FFMPEG"
    if importlib.util.find_spec("av") is not None:
        return "pyav"
    return None


def write_animation(path, frames, fps: float = 4.0) -> str:
    """Write frames as a GIF or MP4; returns the path written (a .gif if MP4 is unavailable)."""
    import imageio.v3 as iio

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".gif", ".mp4"):
        raise ValueError(f"--out must end in .gif or .mp4, got {str(path)!r}")
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    if ext == ".mp4":
        plugin = _mp4_plugin()
        if plugin == "FFMPEG":
            iio.imwrite(path, np.stack(frames), plugin="FFMPEG", fps=fps, macro_block_size=1)
            return str(path)
        if plugin == "pyav":
            iio.imwrite(path, np.stack(frames), plugin="pyav", codec="libx264", fps=int(round(fps)))
            return str(path)
        gif = path.with_suffix(".gif")
        print(f"MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg) or PyAV; writing a GIF, "
              f"{gif}, instead", file=sys.stderr)
        path = gif
    iio.imwrite(path, np.stack(frames), plugin="pillow", duration=1000.0 / fps, loop=0)
    return str(path)
