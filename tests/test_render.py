"""Rendering: rgb_array frames of the 3D scene, the "human" window on a headless machine, Fig. 7-style tracks."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.image
import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.figure import Figure

from uav_cluster import ClusterConfig, UAVClusterEnv, parallel_env, render

CONFIG = ClusterConfig(n_uavs=4)
# Four UAVs far apart (no links at the default 30 m range), inside the 100 m cube.
POSITIONS = np.array([[-30.0, -30.0, 0.0], [30.0, 30.0, 0.0], [0.0, 30.0, -30.0], [20.0, -20.0, 20.0]])


def _pixels_of(image: np.ndarray, rgb: np.ndarray, tolerance: int = 1) -> int:
    """Number of pixels of an (H, W, 3) uint8 image within ``tolerance`` of a colour."""
    return int((np.abs(image.astype(np.int64) - rgb).max(axis=-1) <= tolerance).sum())


def _uav_rgb(n: int) -> np.ndarray:
    return (colormaps["tab10"](np.arange(n))[:, :3] * 255).round().astype(np.int64)


def test_frame_shape_and_content() -> None:
    frame = render.render_frame(POSITIONS, CONFIG)
    assert frame.shape == (render.FRAME_HEIGHT, render.FRAME_WIDTH, 3)
    assert frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50  # not blank
    # Every UAV is drawn, each in its own colour.
    for rgb in _uav_rgb(CONFIG.n_uavs):
        assert _pixels_of(frame, rgb) >= 10, rgb
    # The navigator is a black star at the centre of the cube.
    assert _pixels_of(frame, np.zeros(3, dtype=np.int64), tolerance=10) >= 20


def test_frame_reuse_draws_each_scene_alike() -> None:
    moved = POSITIONS * 0.5
    first = render.render_frame(POSITIONS, CONFIG, title="a")
    other = render.render_frame(moved, CONFIG)
    smaller_cube = render.render_frame(POSITIONS * 0.3, CONFIG.replace(cube_size=40.0))
    again = render.render_frame(POSITIONS, CONFIG, title="a")
    np.testing.assert_array_equal(first, again)  # nothing of the scenes in between is left over
    assert (first != other).any() and (first != smaller_cube).any()


def test_links_and_tracks_are_drawn() -> None:
    chain = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0], [30.0, 0.0, 0.0]])
    linked = render.render_frame(chain, CONFIG)  # 10 m apart: linked at 30 m
    unlinked = render.render_frame(chain, CONFIG.replace(comm_range=5.0))
    assert (linked != unlinked).any(axis=-1).sum() > 30
    track = np.linspace(np.zeros_like(POSITIONS), POSITIONS, 20)
    with_track = render.render_frame(POSITIONS, CONFIG, track=track)
    without = render.render_frame(POSITIONS, CONFIG)
    assert (with_track != without).any(axis=-1).sum() > 100


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="positions"):
        render.render_frame(POSITIONS[:3], CONFIG)
    with pytest.raises(ValueError, match="track"):
        render.render_frame(POSITIONS, CONFIG, track=POSITIONS)
    with pytest.raises(ValueError, match="frame"):
        render.show_frame(np.zeros((4, 4), dtype=np.uint8))


@pytest.mark.parametrize("face", ["gym", "parallel"])
def test_env_rgb_array(face: str) -> None:
    if face == "gym":
        env = UAVClusterEnv(render_mode="rgb_array", n_uavs=6)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        frame = env.render()
    else:
        par = parallel_env(render_mode="rgb_array", n_uavs=6)
        par.reset(seed=0)
        par.step({a: par.action_space(a).sample() for a in par.agents})
        frame = par.render()
        np.testing.assert_array_equal(frame, render.render_frame(par.sim.positions[0], par.config, track=par.track))
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (render.FRAME_HEIGHT, render.FRAME_WIDTH, 3) and frame.dtype == np.uint8
    for rgb in _uav_rgb(6):
        assert _pixels_of(frame, rgb) >= 5, rgb
    with pytest.warns(UserWarning, match="render_mode"):
        assert parallel_env().render() is None  # no render_mode: a warning, no frame


def test_human_mode_headless() -> None:
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame = render.render_frame(POSITIONS, CONFIG)
    figure = render.show_frame(frame)
    assert plt.fignum_exists(figure.number)
    shown = figure.axes[0].images[0]
    np.testing.assert_array_equal(shown.get_array(), frame)
    moved = render.render_frame(POSITIONS * 0.5, CONFIG)
    assert render.show_frame(moved, figure) is figure  # the window is reused
    np.testing.assert_array_equal(shown.get_array(), moved)
    render.close_figure(figure)
    assert not plt.fignum_exists(figure.number)
    assert render.show_frame(frame, figure) is not figure  # a closed window is opened again
    plt.close("all")

    par = parallel_env(render_mode="human", n_uavs=3, max_steps=3)
    par.reset(seed=0)
    while par.agents:
        assert par.step(dict.fromkeys(par.agents, 0))[0]
    window = par._viewer._figure
    assert window is not None and plt.fignum_exists(window.number)
    par.close()
    assert par._viewer._figure is None and not plt.fignum_exists(window.number)


def test_plot_tracks_writes_png(tmp_path: Path) -> None:
    env = UAVClusterEnv(n_uavs=5)
    env.reset(seed=2)
    for _ in range(15):
        env.step(env.action_space.sample())
    track = env.track
    config = env.config
    path = tmp_path / "runs" / "tracks.png"  # the folder does not exist yet
    figure = render.plot_tracks(track, config, path=path, title="tracks")
    assert isinstance(figure, Figure)
    image = matplotlib.image.imread(path)
    width, height = (figure.get_size_inches() * figure.dpi).round().astype(int)
    assert image.shape[:2] == (height, width) and image.shape[2] in (3, 4)
    pixels = (image[..., :3] * 255).round().astype(np.uint8)
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50
    for rgb in _uav_rgb(config.n_uavs):  # a line and a final dot per UAV
        assert _pixels_of(pixels, rgb) >= 10, rgb
    assert render.plot_tracks(track, config) is not figure  # no path: nothing saved, a new figure

    own = Figure()
    ax = own.add_subplot(projection="3d")
    assert render.plot_tracks(track, config, ax=ax) is own
    assert ax.collections  # drawn on the given axes
    with pytest.raises(ValueError, match="3D"):
        render.plot_tracks(track, config, ax=Figure().add_subplot())
    with pytest.raises(ValueError, match="track"):
        render.plot_tracks(track[:, :3], config)
