"""Episode pictures: the final-frame image, GIF animations, and eval.render."""

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from PIL import Image

from hybridnav.evaluation import evaluate
from hybridnav.rendering import EpisodeTrace, episode_frames, render_episode_image, save_episode
from hybridnav.rendering.episode import GOAL, OBSTACLE, ROBOT, START, STATIC

CONF = Path(__file__).resolve().parents[1] / "conf"


def small_trace(title="astar | episode 0 | success in 4 steps") -> EpisodeTrace:
    blocked = np.zeros((5, 6), dtype=bool)
    blocked[0, 0] = True
    robot = np.array([[2, 0], [2, 1], [2, 2], [2, 3], [2, 4]])
    obstacles = np.array([[[4, 5]], [[4, 4]], [[4, 3]], [[4, 2]], [[4, 1]]])
    return EpisodeTrace(
        blocked=blocked,
        robot=robot,
        obstacles=obstacles,
        guidance=robot.copy(),
        goal=(2, 4),
        title=title,
        fov=3,
    )


def colour_at(img: np.ndarray, cell, px: int, title_px: int) -> tuple:
    r, c = cell
    return tuple(int(v) for v in img[title_px + r * px + px // 2, c * px + px // 2])


def test_render_episode_image_draws_map_robot_obstacles_and_markers():
    px = 10
    img = render_episode_image(small_trace(), cell_px=px)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    title_px = img.shape[0] - 5 * px
    assert img.shape[1] == 6 * px and title_px > 0
    assert colour_at(img, (0, 0), px, title_px) == STATIC
    assert colour_at(img, (2, 4), px, title_px) == ROBOT  # the robot ends on the goal
    assert colour_at(img, (4, 1), px, title_px) == OBSTACLE
    # The start square (near its corner; the trajectory crosses its centre) and the goal outline.
    assert tuple(int(v) for v in img[title_px + 2 * px + 2, 0 * px + 2]) == START
    goal_edge = img[title_px + 2 * px, 4 * px + px // 2]
    assert tuple(int(v) for v in goal_edge) == GOAL
    # The title bar holds text (dark pixels on white).
    assert (img[:title_px] < 100).any()


def test_collision_is_ringed_on_the_last_frame_only():
    px = 10
    plain = render_episode_image(small_trace(), cell_px=px)
    trace = small_trace()
    trace.outcome = "collision"
    ringed = render_episode_image(trace, cell_px=px)
    title_px = plain.shape[0] - 5 * px
    ring = ringed[title_px : title_px + 5 * px] != plain[title_px : title_px + 5 * px]
    assert ring.any()
    rows, cols = np.nonzero(ring.any(-1))
    assert abs(rows.mean() / px - 2.5) < 0.5 and abs(cols.mean() / px - 4.5) < 0.5  # around the robot
    first = episode_frames(trace, cell_px=px)[0]
    assert np.array_equal(first, episode_frames(small_trace(), cell_px=px)[0])


def test_episode_frames_one_per_step_and_subsampled():
    trace = small_trace()
    frames = episode_frames(trace, cell_px=4)
    assert len(frames) == trace.steps + 1
    assert not np.array_equal(frames[0], frames[-1])
    long = EpisodeTrace(
        blocked=trace.blocked,
        robot=np.repeat(trace.robot, 50, axis=0),
        obstacles=np.repeat(trace.obstacles, 50, axis=0),
        guidance=trace.guidance,
        goal=trace.goal,
    )
    assert len(episode_frames(long, cell_px=2, max_frames=20)) == 20


def test_save_episode_writes_a_gif_that_decodes(tmp_path):
    trace = small_trace()
    save_episode(trace, tmp_path / "ep.gif", tmp_path / "ep.png", fps=10, cell_px=6)
    with Image.open(tmp_path / "ep.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == trace.steps + 1
        gif.seek(gif.n_frames - 1)
        gif.convert("RGB").load()
    with Image.open(tmp_path / "ep.png") as png:
        assert png.size == (6 * 6, render_episode_image(trace, cell_px=6).shape[0])


def test_save_episode_rejects_bad_settings(tmp_path):
    with pytest.raises(ValueError, match="fps"):
        save_episode(small_trace(), tmp_path / "x.gif", fps=0)
    with pytest.raises(ValueError, match="max_frames"):
        episode_frames(small_trace(), max_frames=1)


def test_eval_render_writes_gifs_and_pngs(tmp_path):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(
            "eval",
            overrides=[
                "policy=astar_replan",
                "map.height=12",
                "map.width=12",
                "env.dynamic_density=0.05",
                "eval.episodes=3",
                "eval.render=2",
                "eval.progress=false",
            ],
        )
    evaluate(cfg, tmp_path, echo=False)
    renders = tmp_path / "renders"
    assert sorted(p.name for p in renders.iterdir()) == [
        "episode_0000.gif",
        "episode_0000.png",
        "episode_0001.gif",
        "episode_0001.png",
    ]
    rows = (tmp_path / "episodes.csv").read_text().splitlines()[1:]
    for k in range(2):
        steps = int(rows[k].split(",")[6])
        with Image.open(renders / f"episode_{k:04d}.gif") as gif:
            assert gif.n_frames == steps + 1
        with Image.open(renders / f"episode_{k:04d}.png") as png:
            assert png.mode == "RGB" and png.size[0] > 0
