"""Pictures of a UAV cluster: rgb_array frames of the 3D scene and tracks like the paper's Fig. 7.

Everything is drawn in the cluster frame (eq. 5), in metres: x along the navigator's velocity
v_o(t0), y to the right, z down (the z axis is drawn inverted, so that up is up). A scene shows
the state-space cube S as a wireframe, the virtual navigator at the origin with an arrow along
its direction of flight, the UAVs, the links between them (eq. 11, :func:`uav_cluster.graph.adjacency`
at the config's link range) and, optionally, the tracks flown so far.

matplotlib is imported inside the functions only, so that ``import uav_cluster`` stays light.
Frames are drawn on an Agg canvas of their own (not through pyplot), whatever pyplot's backend is;
only :func:`show_frame` (``render_mode="human"``) opens a pyplot window.

Links are those in range: a link that ``link_dropout`` took down during a step is drawn.
"""

from __future__ import annotations

import itertools
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uav_cluster import graph
from uav_cluster.config import ClusterConfig

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FRAME_HEIGHT", "FRAME_WIDTH", "Viewer", "close_figure", "plot_tracks", "render_frame", "show_frame"]

#: Size of a frame returned by :func:`render_frame`, pixels.
FRAME_WIDTH, FRAME_HEIGHT = 480, 480
_DPI = 100
_CUBE_COLOR = "0.65"
_LINK_COLOR = "tab:blue"
_NAVIGATOR_COLOR = "black"

# One Agg figure reused by render_frame (a fresh 3D figure costs more than the drawing itself).
_frame_lock = threading.Lock()
_frame_figure: Figure | None = None
_frame_static_key: float | None = None  # the half-extent the reused axes are set up for


def _check_positions(positions: np.ndarray, config: ClusterConfig) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (config.n_uavs, 3):
        raise ValueError(f"positions must have shape (n_uavs, 3) = {(config.n_uavs, 3)}, got {p.shape}")
    return p


def _check_track(track: np.ndarray | None, config: ClusterConfig) -> np.ndarray | None:
    if track is None:
        return None
    t = np.asarray(track, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != (config.n_uavs, 3) or t.shape[0] < 1:
        raise ValueError(f"track must have shape (T, n_uavs, 3) = (T, {config.n_uavs}, 3) with T >= 1, got {t.shape}")
    return t


def _uav_colors(n: int) -> np.ndarray:
    """One RGBA colour per UAV, (n, 4): tab10 / tab20 while they last, then evenly spaced on turbo."""
    from matplotlib import colormaps

    if n <= 10:
        return colormaps["tab10"](np.arange(n))
    if n <= 20:
        return colormaps["tab20"](np.arange(n))
    return colormaps["turbo"](np.linspace(0.05, 0.95, n))


def _cube_edges(h: float) -> np.ndarray:
    """The 12 edges of the cube [-h, h]^3, (12, 2, 3)."""
    corners = np.array(list(itertools.product((-h, h), repeat=3)))
    i, j = np.nonzero(np.triu((corners[:, None, :] != corners[None, :, :]).sum(axis=-1) == 1))
    return np.stack([corners[i], corners[j]], axis=1)


def _link_segments(positions: np.ndarray, config: ClusterConfig) -> np.ndarray:
    """Segments of the links between UAVs in range (eq. 11), (links, 2, 3)."""
    i, j = np.nonzero(np.triu(graph.adjacency(positions, config.link_range), 1))
    return np.stack([positions[i], positions[j]], axis=1)


def _draw_static(ax: Any, config: ClusterConfig) -> None:
    """Draw what depends on the config only on a 3D axes: cube, navigator, limits, labels."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    h = config.half_extent
    ax.add_collection3d(Line3DCollection(_cube_edges(h), colors=_CUBE_COLOR, linewidths=0.8))
    ax.scatter([0.0], [0.0], [0.0], marker="*", s=120, c=_NAVIGATOR_COLOR, depthshade=False)
    # The navigator flies along +x of the cluster frame.
    ax.quiver(0.0, 0.0, 0.0, 0.3 * h, 0.0, 0.0, color=_NAVIGATOR_COLOR, linewidth=1.0, arrow_length_ratio=0.25)
    ax.set_xlim(-h, h)
    ax.set_ylim(-h, h)
    ax.set_zlim(h, -h)  # inverted: z points down in the cluster frame
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z (down) [m]")


def _draw_dynamic(
    ax: Any,
    positions: np.ndarray,
    config: ClusterConfig,
    track: np.ndarray | None,
    uav_size: float,
    alive: np.ndarray | None = None,
    links: np.ndarray | None = None,
) -> list[Any]:
    """Draw tracks, links and UAVs on a 3D axes (only those alive, where ``alive`` (T, n) is given); return the artists."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    colors = _uav_colors(config.n_uavs)
    artists: list[Any] = []
    if track is not None and track.shape[0] > 1:
        # One collection for every step of every UAV: segment (t, i) goes from track[t, i] to track[t + 1, i].
        segments = np.stack([track[:-1], track[1:]], axis=2).reshape(-1, 2, 3)  # ((T - 1) * n, 2, 3)
        segment_colors = np.tile(colors, (track.shape[0] - 1, 1))
        if alive is not None:  # a UAV's track ends where it was lost
            flown = (alive[:-1] & alive[1:]).reshape(-1)
            segments, segment_colors = segments[flown], segment_colors[flown]
        tracks = Line3DCollection(segments, colors=segment_colors, linewidths=1.0)
        artists.append(ax.add_collection3d(tracks, autolim=False))
    present = np.ones(config.n_uavs, dtype=bool) if alive is None else alive[-1]
    if links is None:
        segments_up = _link_segments(positions[present], config)
    else:
        i, j = np.nonzero(np.triu(links, 1))
        segments_up = np.stack([positions[i], positions[j]], axis=1)
    if len(segments_up):
        link_lines = Line3DCollection(segments_up, colors=_LINK_COLOR, linewidths=1.2, alpha=0.7)
        artists.append(ax.add_collection3d(link_lines, autolim=False))
    x, y, z = positions[present].T
    artists.append(ax.scatter(x, y, z, c=colors[present], s=uav_size, depthshade=False, edgecolors="black", linewidths=0.4))
    if alive is not None and track is not None and not present.all():
        # each lost UAV: a cross where it was last in the cluster
        last = np.array([np.flatnonzero(alive[:, i]).max(initial=0) for i in np.flatnonzero(~present)])
        lx, ly, lz = track[last, np.flatnonzero(~present)].T
        artists.append(ax.scatter(lx, ly, lz, marker="x", c="black", s=uav_size * 1.5, depthshade=False, label="lost UAV"))
    return artists


def render_frame(
    positions: np.ndarray,
    config: ClusterConfig,
    track: np.ndarray | None = None,
    title: str | None = None,
) -> np.ndarray:
    """
    Draw the 3D scene of one cluster as an RGB image.

    :param positions: UAV positions relative to the navigator in the cluster frame, metres, (n, 3)
    :param config: the cluster's config (cube, number of UAVs, link range)
    :param track: positions of the episode so far, (T, n, 3), drawn as one line per UAV; None for none
    :param title: a title above the scene
    :return: the frame, ``(FRAME_HEIGHT, FRAME_WIDTH, 3)`` uint8
    """
    global _frame_figure, _frame_static_key
    p = _check_positions(positions, config)
    t = _check_track(track, config)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with _frame_lock:
        if _frame_figure is None:
            _frame_figure = Figure(figsize=(FRAME_WIDTH / _DPI, FRAME_HEIGHT / _DPI), dpi=_DPI)
            FigureCanvasAgg(_frame_figure)
            _frame_figure.add_subplot(projection="3d")
            _frame_figure.subplots_adjust(left=0.0, right=0.95, bottom=0.02, top=0.95)
        figure = _frame_figure
        ax = figure.axes[0]
        # Axes, ticks and cube are kept between frames of the same cube (most of the drawing cost).
        if _frame_static_key != config.half_extent:
            ax.cla()
            _draw_static(ax, config)
            _frame_static_key = config.half_extent
        artists = _draw_dynamic(ax, p, config, t, uav_size=30.0)
        ax.set_title("" if title is None else title)
        try:
            figure.canvas.draw()
            rgba = np.asarray(figure.canvas.buffer_rgba())  # type: ignore[attr-defined]
            return np.array(rgba[..., :3])
        finally:
            for artist in artists:
                artist.remove()


def _is_interactive_backend() -> bool:
    """Whether pyplot's backend can show a window (third-party backends are assumed to)."""
    import matplotlib

    backend = matplotlib.get_backend().lower()
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        non_interactive = set(backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE))
    except ImportError:  # matplotlib < 3.9
        non_interactive = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}
    return backend not in non_interactive


def show_frame(frame: np.ndarray, figure: Figure | None = None, pause: float = 0.001) -> Figure:
    """
    Show a frame in a pyplot window (``render_mode="human"``), reusing the window of earlier frames.

    On a non-interactive backend (a headless machine with Agg) the figure is drawn but not shown.

    :param frame: an RGB image, (H, W, 3) uint8, e.g. from :func:`render_frame`
    :param figure: the figure returned by the previous call; None (or a closed window) opens a new one
    :param pause: seconds given to the GUI event loop (``plt.pause``) after drawing
    :return: the figure to pass to the next call and, at the end, to :func:`close_figure`
    """
    import matplotlib.pyplot as plt

    image = np.asarray(frame)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"frame must be an RGB image of shape (H, W, 3), got {image.shape}")
    if figure is None or not plt.fignum_exists(figure.number):
        figure = plt.figure(figsize=(image.shape[1] / _DPI, image.shape[0] / _DPI), dpi=_DPI)
        ax = figure.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        ax.imshow(image)
    else:
        figure.axes[0].images[0].set_data(image)
    if _is_interactive_backend():
        figure.canvas.draw_idle()
        plt.pause(pause)
    else:
        figure.canvas.draw()
    return figure


def close_figure(figure: Figure | None) -> None:
    """
    Close a figure opened by :func:`show_frame` (None does nothing).

    :param figure: the figure to close
    """
    if figure is None:
        return
    import matplotlib.pyplot as plt

    plt.close(figure)


def plot_tracks(
    tracks: np.ndarray,
    config: ClusterConfig,
    path: str | Path | None = None,
    title: str | None = None,
    ax: Any = None,
    alive: np.ndarray | None = None,
    jammer: np.ndarray | None = None,
    links: np.ndarray | None = None,
) -> Figure:
    """
    Plot the tracks of one episode as in the paper's Fig. 7: a line per UAV, a dot at its final
    position and the links of the final positions, in the cluster frame.

    With ``alive``, a lost UAV's line ends where it was lost, at a black cross, and it has no dot or
    links. With ``jammer``, the jammer's path in the cluster frame is a dashed red line, with a red
    triangle where it comes closest to the navigator. ``links`` draws the links given (e.g. those up under
    the jamming, :attr:`ClusterSim.links`) instead of those in range.

    Without ``ax`` the figure is a standalone Agg figure, not registered with pyplot (so drawing
    many in a loop leaks nothing): save it with ``path`` or ``figure.savefig``, or show it in a
    notebook.

    :param tracks: positions relative to the navigator in the cluster frame, metres, (T, n, 3), e.g.
        ``UAVClusterEnv.track``
    :param config: the cluster's config
    :param path: where to save a PNG (parent folders are created); None saves nothing
    :param title: a title above the plot
    :param ax: a 3D axes (``projection="3d"``) to draw on instead of a new figure
    :param alive: which UAVs are in the cluster at each step of ``tracks``, (T, n) bool; None: all of them
    :param jammer: the jammer's position at each step of ``tracks`` in the cluster frame, metres, (T, 3)
    :param links: the links of the final positions, (n, n) bool; None: those within the link range
    :return: the figure drawn on
    """
    t = _check_track(tracks, config)
    assert t is not None
    alive, jammer, links = _checked_track_extras(t, config, alive, jammer, links)
    if ax is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        figure = Figure(figsize=(6.0, 6.0), dpi=_DPI)
        FigureCanvasAgg(figure)
        ax = figure.add_subplot(projection="3d")
    else:
        if getattr(ax, "name", None) != "3d":
            raise ValueError(f"ax must be a 3D axes (projection='3d'), got {type(ax).__name__}")
        figure = ax.figure
    _draw_static(ax, config)
    _draw_dynamic(ax, t[-1], config, t, uav_size=40.0, alive=alive, links=links)
    if jammer is not None:
        h = config.half_extent
        inside = np.all(np.abs(jammer) <= h, axis=1)  # the part of its path inside the cube
        jammer_path = np.where(inside[:, None], jammer, np.nan)
        ax.plot(*jammer_path.T, linestyle="--", color="red", linewidth=1.2, label="jammer")
        closest = int(np.argmin(np.linalg.norm(jammer, axis=1)))
        ax.scatter(*jammer[closest], marker="^", c="red", s=80, depthshade=False)
    if title is not None:
        ax.set_title(title)
    if path is not None:
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(target, format="png")
    return figure


def _checked_track_extras(
    t: np.ndarray, config: ClusterConfig, alive: np.ndarray | None, jammer: np.ndarray | None, links: np.ndarray | None
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """:func:`plot_tracks`' ``alive``, ``jammer`` and ``links`` as arrays; a ``ValueError`` naming one of another shape."""
    if alive is not None:
        alive = np.asarray(alive)
        if alive.shape != t.shape[:2] or alive.dtype != bool:
            raise ValueError(
                f"alive must be a bool array of shape (T, n_uavs) = {t.shape[:2]}, got {alive.dtype} {alive.shape}"
            )
    if jammer is not None:
        jammer = np.asarray(jammer, dtype=np.float64)
        if jammer.shape != (t.shape[0], 3):
            raise ValueError(f"jammer must have shape (T, 3) = ({t.shape[0]}, 3), got {jammer.shape}")
    if links is not None:
        links = np.asarray(links)
        if links.shape != (config.n_uavs, config.n_uavs) or links.dtype != bool:
            n = config.n_uavs
            raise ValueError(
                f"links must be a bool array of shape (n_uavs, n_uavs) = ({n}, {n}), got {links.dtype} {links.shape}"
            )
    return alive, jammer, links


class Viewer:
    """
    The rendering of one cluster that the env faces share: a frame for ``"rgb_array"``, a window for ``"human"``.

    :param render_mode: None, ``"rgb_array"`` or ``"human"``
    """

    def __init__(self, render_mode: str | None) -> None:
        self.render_mode = render_mode
        self._figure: Figure | None = None

    def render(self, positions: np.ndarray, config: ClusterConfig, track: np.ndarray | None = None) -> np.ndarray | None:
        """The scene as an (H, W, 3) uint8 image (``"rgb_array"``), or drawn in the window (``"human"``, returns None)."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        frame = render_frame(positions, config, track=track)
        if self.render_mode == "rgb_array":
            return frame
        self._figure = show_frame(frame, self._figure)
        return None

    def close(self) -> None:
        """Close the window, if one is open."""
        if self._figure is not None:
            close_figure(self._figure)
            self._figure = None
