"""Figures like the paper's, drawn from a flight log (offline or flown).

``field.png``       the velocity field over the area, path and obstacles (Fig. 2 / Fig. 4)
``trajectory.png``  the path, obstacles (and the field's margin), the flown track, the start x
                    (Fig. 5 / Fig. 7)
``errors.png``      position error and speed error against time (Fig. 6 / Fig. 8)
``control.png``     the law's internals: tilt and desired tilt, z2..z4, when each saturator clipped
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from companion.core.field import FieldOptions, Obstacle, VelocityField, path_from_meta  # noqa: E402
from companion.app.flightlog import FlightLog  # noqa: E402


def field_from_meta(meta: dict) -> VelocityField:
    """The velocity field a log was flown with, rebuilt from its metadata."""
    path = path_from_meta(meta["path"])
    obstacles = tuple(
        Obstacle(tuple(o["centre_enu_m"]), o["radius_m"], o.get("name", ""), o.get("sense", 0)) for o in meta["obstacles"]
    )
    return VelocityField(path, obstacles, meta["gamma_per_m"], meta["speed_m_s"], FieldOptions(**meta["options"]),
                         windward_m=tuple(meta.get("windward_m", (0.0, 0.0))))


def _extent(field: VelocityField, east: np.ndarray, north: np.ndarray) -> tuple[float, float, float, float]:
    xs = list(east) + [o.centre_enu_m[0] + s * o.radius_m for o in field.obstacles for s in (-1, 1)]
    ys = list(north) + [o.centre_enu_m[1] + s * o.radius_m for o in field.obstacles for s in (-1, 1)]
    if field.path.closed:
        pts = field.path.points_enu_m(720)
        xs += [float(pts[:, 0].min()), float(pts[:, 0].max())]
        ys += [float(pts[:, 1].min()), float(pts[:, 1].max())]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    pad = 0.08 * max(x1 - x0, y1 - y0, 1.0)
    return x0 - pad, x1 + pad, y0 - pad, y1 + pad


def _draw_geometry(ax, field: VelocityField) -> None:
    if field.path.closed:
        pts = field.path.points_enu_m(720)
        pts = np.vstack((pts, pts[:1]))
        ax.plot(pts[:, 0], pts[:, 1], "--", color="tab:green", lw=1.5, label="desired path")
    else:
        p, h = field.path.point_enu_m, field.path.heading_enu_rad
        s = np.array([-1e3, 1e3])
        ax.plot(p[0] + s * np.cos(h), p[1] + s * np.sin(h), "--", color="tab:green", lw=1.5, label="desired path")
    # each obstacle's field disc: the margin, and the wind margin it was flown with (grown by half
    # its length and moved half of it upwind: VelocityField.windward_m)
    wx, wy = (0.5 * float(x) for x in field.windward_m)
    margin = field.options.margin_m + math.hypot(wx, wy)
    for i, o in enumerate(field.obstacles):
        ax.add_patch(plt.Circle(o.centre_enu_m, o.radius_m, color="0.45", alpha=0.6, label="obstacle" if i == 0 else None))
        if margin > 0:
            ax.add_patch(
                plt.Circle((o.centre_enu_m[0] + wx, o.centre_enu_m[1] + wy), o.radius_m + margin, fill=False, ls=":",
                           color="0.3", label="field margin" if i == 0 else None)
            )
        if o.name:
            ax.annotate(o.name, o.centre_enu_m, ha="center", va="center", color="white", fontsize=8)


def plot_field(log: FlightLog, path: Path) -> None:
    field = field_from_meta(log.meta)
    x0, x1, y0, y1 = _extent(field, log.columns["east_m"], log.columns["north_m"])
    n = 32
    xs, ys = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
    v = field.grid(xs, ys)
    gx, gy = np.meshgrid(xs, ys)
    inside = np.zeros_like(gx, dtype=bool)
    for o in field.obstacles:
        inside |= np.hypot(gx - o.centre_enu_m[0], gy - o.centre_enu_m[1]) < o.radius_m
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.quiver(gx[~inside], gy[~inside], v[..., 0][~inside], v[..., 1][~inside], color="tab:blue", scale=40, width=0.0025)
    _draw_geometry(ax, field)
    ax.set(xlabel="east x (m)", ylabel="north y (m)", title=f"Velocity field: {log.meta.get('mission', '')}")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_trajectory(log: FlightLog, path: Path) -> None:
    field = field_from_meta(log.meta)
    c = log.columns
    fig, ax = plt.subplots(figsize=(7, 6))
    _draw_geometry(ax, field)
    ax.plot(c["east_m"], c["north_m"], color="tab:red", lw=1.3, label="vehicle")
    if len(c["east_m"]):
        ax.plot(c["east_m"][0], c["north_m"][0], "x", color="k", ms=10, mew=2, label="start")
    x0, x1, y0, y1 = _extent(field, c["east_m"], c["north_m"])
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set(xlabel="east x (m)", ylabel="north y (m)", title=f"Trajectory: {log.meta.get('mission', '')}")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _follow_time(log: FlightLog) -> tuple[np.ndarray, np.ndarray]:
    follow = np.array([p == "follow" for p in log.columns["phase"]], dtype=bool)
    t = log.columns["t_s"][follow]
    return (t - t[0] if len(t) else t), follow


def plot_errors(log: FlightLog, path: Path) -> None:
    t, follow = _follow_time(log)
    c = log.columns
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    floor = 1e-4  # errors are >= 0; a log axis shows both the approach and the settled tail
    a1.plot(t, np.maximum(c["path_error_m"][follow], floor), color="tab:blue")
    a1.axhline(0.5, color="0.6", ls=":", lw=1, label="0.5 m")
    a1.axhline(0.05, color="0.6", ls="--", lw=1, label="0.05 m")
    a1.set(ylabel="position error (m)", title="Position error |xi~| and speed error |[e_x', e_y']|")
    a1.set_yscale("log")
    a1.set_ylim(bottom=floor)
    a1.legend(fontsize=8, loc="upper right")
    a2.plot(t, np.maximum(c["speed_error_m_s"][follow], floor), color="tab:red")
    a2.axhline(0.01, color="0.6", ls="--", lw=1, label="0.01 m/s")
    a2.set_yscale("log")
    a2.set_ylim(bottom=floor)
    a2.legend(fontsize=8, loc="upper right")
    a2.set(xlabel="time since engagement (s)", ylabel="speed error (m/s)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_control(log: FlightLog, path: Path) -> None:
    t, follow = _follow_time(log)
    c = log.columns
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for axis, colour in (("east", "tab:blue"), ("north", "tab:orange")):
        axes[0].plot(t, c[f"tilt_{axis}"][follow], color=colour, label=f"tilt {axis}")
        axes[0].plot(t, c[f"tilt_des_{axis}"][follow], color=colour, ls="--", label=f"desired {axis}")
        for k, ls in ((2, "-"), (3, "--"), (4, ":")):
            axes[1].plot(t, c[f"z{k}_{axis}"][follow], color=colour, ls=ls, label=f"z{k} {axis}")
    for k in range(1, 5):
        active = np.maximum(c[f"sat{k}_east"][follow], c[f"sat{k}_north"][follow])
        axes[2].fill_between(t, k - 0.4, k + 0.4, where=active > 0.5, step="post", color="tab:red", alpha=0.7, lw=0)
    axes[0].set(ylabel="tilt t = b_xy/b_z")
    axes[1].set(ylabel="z values")
    axes[2].set(ylabel="saturator clipping", xlabel="time since engagement (s)", yticks=[1, 2, 3, 4],
                yticklabels=["s1", "s2", "s3", "s4"], ylim=(0.4, 4.6))
    axes[2].grid(alpha=0.3)
    for a in axes[:2]:
        a.legend(fontsize=7, ncol=3)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_figures(log: FlightLog, directory: str | Path) -> list[Path]:
    """Write all figures into `directory`; returns their paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for name, fn in (("field", plot_field), ("trajectory", plot_trajectory), ("errors", plot_errors), ("control", plot_control)):
        p = d / f"{name}.png"
        fn(log, p)
        out.append(p)
    return out
