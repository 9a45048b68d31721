"""Pictures of episodes: frames, final-frame images and GIF animations (numpy + PIL, no env imports).

An episode is described by plain arrays (an :class:`EpisodeTrace`), so anything that steps the env
(the evaluation runner, a training loop) can record one and draw it. Cells are ``(row, col)``.

Drawing conventions (see the README, "Pictures"): free cells white, static obstacles dark grey, the
A* guidance P_g a light-blue band, the robot's trajectory so far a blue line ending in the robot (blue
disc), moving obstacles orange discs with fading trails of their last ``trail`` cells, the start a
green square, the goal a red outline, the robot's field of view a thin outline; the title names the
outcome, and a collision is marked by a red ring around the robot in the last frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from hybridnav.files import write_atomic

FREE = (245, 245, 245)
STATIC = (45, 45, 50)
GUIDANCE = (160, 205, 240)
TRAJECTORY = (30, 90, 200)
ROBOT = (20, 60, 170)
OBSTACLE = (240, 130, 20)
START = (40, 170, 60)
GOAL = (215, 40, 40)
FOV = (120, 120, 200)
TITLE_BG = (255, 255, 255)
TITLE_FG = (20, 20, 20)

MAX_IMAGE_PX = 560  # default cell size keeps the grid near this many pixels wide


@dataclass
class EpisodeTrace:
    """Everything needed to draw one episode."""

    blocked: np.ndarray  # (H, W) bool, static obstacles
    robot: np.ndarray  # (T + 1, 2) int, robot (row, col) before the first step and after each step
    obstacles: np.ndarray  # (T + 1, K, 2) int, the active moving obstacles at the same instants (K may be 0)
    guidance: np.ndarray  # (L + 1, 2) int, the A* guidance from start to goal
    goal: tuple[int, int]  # robot goal (row, col)
    title: str = ""  # outcome line, e.g. "astar | episode 3 | success in 57 steps"
    fov: int | None = None  # field-of-view size S (outline drawn around the robot), None for none
    outcome: str = ""  # "success", "collision" or "timeout"; a collision is ringed on the last frame

    @property
    def steps(self) -> int:
        return int(self.robot.shape[0]) - 1


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    return ImageFont.load_default(size=size)


def _cell_px(height: int, width: int, cell_px: int | None) -> int:
    if cell_px is not None:
        if cell_px < 1:
            raise ValueError(f"cell_px must be >= 1, got {cell_px!r}")
        return cell_px
    return int(max(3, min(24, MAX_IMAGE_PX // max(height, width))))


class _Canvas:
    """The static part of an episode's pictures, drawn once, and per-frame overlays."""

    def __init__(self, trace: EpisodeTrace, cell_px: int | None):
        blocked = np.asarray(trace.blocked, dtype=bool)
        if blocked.ndim != 2:
            raise ValueError(f"blocked must be (H, W), got shape {blocked.shape}")
        self.trace = trace
        self.h, self.w = blocked.shape
        self.px = _cell_px(self.h, self.w, cell_px)
        self.title_px = max(16, min(28, self.px * self.w // 28))
        self.font = _font(max(10, self.title_px - 6))
        grid = np.where(blocked[..., None], np.array(STATIC, np.uint8), np.array(FREE, np.uint8))
        base = np.repeat(np.repeat(grid.astype(np.uint8), self.px, 0), self.px, 1)
        img = Image.fromarray(base, "RGB")
        draw = ImageDraw.Draw(img)
        guide = np.asarray(trace.guidance).reshape(-1, 2)
        if len(guide) >= 2:
            draw.line(self._centres(guide), fill=GUIDANCE, width=max(2, self.px // 2))
        s = tuple(int(v) for v in guide[0]) if len(guide) else tuple(int(v) for v in trace.robot[0])
        self._square(draw, s, START, shrink=0.1)
        self._square(draw, tuple(int(v) for v in trace.goal), GOAL, shrink=0.1)
        self.base = img

    def _centres(self, cells: np.ndarray) -> list[tuple[float, float]]:
        half = self.px / 2.0
        return [(float(c) * self.px + half, float(r) * self.px + half) for r, c in cells]

    def _square(self, draw: ImageDraw.ImageDraw, cell: tuple[int, int], colour, shrink: float) -> None:
        r, c = cell
        m = self.px * shrink
        draw.rectangle(
            [c * self.px + m, r * self.px + m, (c + 1) * self.px - 1 - m, (r + 1) * self.px - 1 - m],
            fill=colour,
        )

    def _disc(self, draw: ImageDraw.ImageDraw, cell, colour, scale: float = 0.42) -> None:
        r, c = float(cell[0]), float(cell[1])
        cx, cy, rad = (c + 0.5) * self.px, (r + 0.5) * self.px, max(1.0, self.px * scale)
        draw.ellipse([cx - rad, cy - rad, cx + rad, cy + rad], fill=colour)

    def frame(self, t: int, trail: int, title: str) -> np.ndarray:
        """(H_px, W_px, 3) uint8 picture after step ``t`` (0 = the start)."""
        tr = self.trace
        img = self.base.copy()
        draw = ImageDraw.Draw(img)
        robot = np.asarray(tr.robot)[: t + 1]
        if tr.fov is not None:
            half = tr.fov // 2
            r, c = (int(v) for v in robot[-1])
            draw.rectangle(
                [
                    (c - half) * self.px,
                    (r - half) * self.px,
                    (c + half + 1) * self.px - 1,
                    (r + half + 1) * self.px - 1,
                ],
                outline=FOV,
                width=1,
            )
        obstacles = np.asarray(tr.obstacles)
        if obstacles.ndim == 3 and obstacles.shape[1] > 0:
            for age in range(min(trail, t), 0, -1):  # oldest first, fading towards the background
                weight = 0.25 + 0.5 * (1.0 - age / (trail + 1))
                colour = tuple(int(FREE[i] + (OBSTACLE[i] - FREE[i]) * weight) for i in range(3))
                for cell in obstacles[t - age]:
                    self._disc(draw, cell, colour, scale=0.22)
            for cell in obstacles[t]:
                self._disc(draw, cell, OBSTACLE)
        if len(robot) >= 2:
            draw.line(self._centres(robot), fill=TRAJECTORY, width=max(1, self.px // 4))
        self._disc(draw, robot[-1], ROBOT, scale=0.38)
        if tr.outcome == "collision" and t == tr.steps:
            r, c = (float(v) for v in robot[-1])
            cx, cy, rad = (c + 0.5) * self.px, (r + 0.5) * self.px, self.px * 0.9
            draw.ellipse([cx - rad, cy - rad, cx + rad, cy + rad], outline=GOAL, width=max(2, self.px // 4))
        gr, gc = (int(v) for v in tr.goal)  # goal outline on top, visible under the robot too
        draw.rectangle(
            [gc * self.px, gr * self.px, (gc + 1) * self.px - 1, (gr + 1) * self.px - 1],
            outline=GOAL,
            width=max(1, self.px // 6),
        )
        canvas = Image.new("RGB", (img.width, img.height + self.title_px), TITLE_BG)
        canvas.paste(img, (0, self.title_px))
        if title:
            ImageDraw.Draw(canvas).text((4, 2), title, fill=TITLE_FG, font=self.font)
        return np.asarray(canvas, dtype=np.uint8)


def render_episode_image(trace: EpisodeTrace, *, trail: int = 3, cell_px: int | None = None) -> np.ndarray:
    """The final frame of an episode as an RGB image.

    Args:
        trace: the recorded episode (see :class:`EpisodeTrace`).
        trail: how many past cells of each moving obstacle to draw as a fading trail.
        cell_px: pixels per grid cell; default fits the grid into about 560 px.

    Returns:
        (H_px, W_px, 3) uint8 array, ready for ``SummaryWriter.add_image(..., dataformats="HWC")``.
    """
    return _Canvas(trace, cell_px).frame(trace.steps, trail, trace.title)


def episode_frames(
    trace: EpisodeTrace, *, trail: int = 3, cell_px: int | None = None, max_frames: int = 300
) -> list[np.ndarray]:
    """Frames (each (H_px, W_px, 3) uint8) of an episode, at most ``max_frames`` of them.

    Longer episodes are subsampled evenly; the first and the last frame are always kept.
    """
    if max_frames < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames!r}")
    canvas = _Canvas(trace, cell_px)
    n = trace.steps + 1
    times = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    frames = []
    for t in times:
        title = trace.title if t == n - 1 else f"{trace.title.split('|')[0].strip()} | step {t}"
        frames.append(canvas.frame(int(t), trail, title))
    return frames


def save_episode(
    trace: EpisodeTrace,
    gif_path: str | Path,
    png_path: str | Path | None = None,
    *,
    fps: float = 8.0,
    trail: int = 3,
    cell_px: int | None = None,
    max_frames: int = 300,
) -> None:
    """Write the episode as an animated GIF (looping) and, optionally, its final frame as a PNG.

    Each file is written atomically (a temporary file in its directory, then ``os.replace``): a reader
    never sees a half-written picture.
    """
    if fps <= 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    frames = episode_frames(trace, trail=trail, cell_px=cell_px, max_frames=max_frames)
    images = [Image.fromarray(f, "RGB") for f in frames]
    duration = [int(round(1000.0 / fps))] * len(images)
    duration[-1] = max(duration[-1], 1500)  # hold the outcome on screen
    _save_atomic(
        images[0],
        gif_path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=duration,
        loop=0,
        optimize=False,
    )
    if png_path is not None:
        _save_atomic(images[-1], png_path, format="PNG")


def _save_atomic(image: Image.Image, path: str | Path, **options) -> None:
    """``image.save(path, **options)`` through a temporary file in the same directory and ``os.replace``."""
    write_atomic(path, lambda tmp: image.save(tmp, **options))
