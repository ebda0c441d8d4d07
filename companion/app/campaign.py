"""``companion campaign SPEC.yaml``: many randomized offline flights, to know how a site or a set of
gains fares before it is flown.

A spec (:class:`CampaignSpec`, format in ``missions/campaign_random.yaml`` and
``missions/campaign_site.yaml``) describes a distribution of flights: either random layouts (a
circle some distance from the start, obstacles of random size anywhere between the two) or the
user's own mission with a randomized start; and, for both, the wind, its gusts, sensor noise,
fidelity, emulated autopilot and field variant.  Each flight is

1. drawn (:func:`plan_flights`): its parameters from ``numpy.random.default_rng([seed, index,
   stream])``, one stream per group (layout, start, wind, noise, choices, seeds), so a flight
   depends on the spec, the seed and its index only, and changing one group (``field:
   [published]`` instead of ``[default]``) leaves the others (the layouts) as they were;
2. written as mission YAML text with a ``simulation:`` section (:mod:`companion.mission.simulation`)
   and loaded through :func:`companion.mission.load_mission`, so a layout the loader refuses is
   recorded as ``refused`` with the loader's message;
3. flown by :func:`companion.app.simulate.simulate` without log rows (:func:`fly_plan`).

Flights run on a local process pool (``workers``, default all cores; the workers are forked from
a process whose kernels are compiled, so they start warm) or, with ``scheduler``, on a Dask
cluster (``distributed.Client``; the cluster's workers need flowpilot installed), through the same
:func:`fly_plan`.  The results are gathered in index order, so the JSONL is the same whatever the
worker count or executor.

Outputs in the output folder: ``flights.jsonl`` (one line a flight: index, parameters, status,
figures, the failure file), ``summary.txt`` (the table also printed), ``clearance.png`` (histogram
of each flight's closest approach to an obstacle), ``failures.png`` (a map of up to 16 failures:
start, circle, obstacles, the track flown) and ``failures/`` (each flight that did not complete, as
a mission file that ``companion simulate FILE`` replays exactly).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import yaml

from companion.mission.simulation import AUTOPILOTS, FIDELITIES, NOISE_KEYS, SimulationEnvironment

VARIANTS = ("default", "published")
DIRECTIONS = ("counter-clockwise", "clockwise")
START_CLEAR_M = 1.0  # a random obstacle's wall stays at least this far from the start
TRACK_EVERY_S = 0.5  # the track kept of each flight (for the failure map), one point per
FAILURE_MAP_MAX = 16

# parameter streams of a flight: numpy.random.default_rng([seed, index, stream])
_LAYOUT, _START, _WIND, _NOISE, _CHOICES, _SEEDS = range(6)

# figures of each flight kept in the JSONL (from companion.mission.report.flight_report)
FIGURES = (
    "status", "collided", "min_clearance_m", "laps", "laps_asked", "t_path_reached_s", "t_path_within_0_5m_s",
    "duration_s", "time_cap_s", "speed_error_p50_after_10s_m_s", "speed_error_p95_after_10s_m_s",
    "speed_error_max_after_10s_m_s", "max_tilt_deg", "max_speed_m_s", "final_path_error_m", "hold_lean_share",
    "min_speed_share", "max_hold_share", "failsafe", "windward_m",
)
HOLD_SHARE_BANDS = (0.5, 0.75)  # the summary's bands of the share of the lean limit the start's hold took


class CampaignSpecError(ValueError):
    """A spec that cannot be used; the message names the file and the field."""


# --- the spec ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """Random layouts: start at (0, 0); the circle's centre ``circle_distance_m`` away on a random
    bearing, radius ``circle_radius_m``, direction drawn from ``direction``; ``obstacle_count``
    obstacles (whole numbers, inclusive) of radius ``obstacle_radius_m``, centres uniform in the
    rectangle from the start to the circle's centre, as wide as the circle plus 2 m on each side
    (overlapping one another and on the path allowed; the wall at least ``START_CLEAR_M`` from
    the start).  Ranges are (lo, hi), uniform.  ``mission`` holds mission keys merged into every
    layout (``vehicle:``, ``limits:``, ``control:``, ``field:`` ...)."""

    circle_distance_m: tuple[float, float] = (20.0, 40.0)
    circle_radius_m: tuple[float, float] = (3.0, 10.0)
    direction: tuple[str, ...] = ("counter-clockwise",)
    obstacle_count: tuple[int, int] = (0, 10)
    obstacle_radius_m: tuple[float, float] = (0.2, 4.0)
    speed_m_s: float = 2.0
    altitude_m: float = 10.0
    end: dict = field(default_factory=lambda: {"laps": 1})
    mission: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SiteStart:
    """The user's mission with its start moved: uniform in a disc of ``radius_m`` about the
    mission's start, or in the ``box`` (east (lo, hi), north (lo, hi) metres of offset)."""

    mission_path: str
    radius_m: float | None = None
    box_m: tuple[tuple[float, float], tuple[float, float]] | None = None


@dataclass(frozen=True)
class Environment:
    """The world of each flight: horizontal wind of a uniform speed in [0, ``wind_max_m_s``] from a
    uniform direction; gusts (standard deviation range, time constant); sensor noise (a range per
    standard deviation, order of :data:`NOISE_KEYS`); fidelity, autopilot and field variant drawn
    uniformly from their lists (``field`` empty: the mission's own variant)."""

    wind_max_m_s: float = 0.0
    gust_std_m_s: tuple[float, float] = (0.0, 0.0)
    gust_time_constant_s: float = 3.0
    sensor_noise: tuple[tuple[float, float], ...] = ((0.0, 0.0),) * 4
    fidelity: tuple[str, ...] = ("autopilot",)
    autopilot: tuple[str, ...] = ("ardupilot",)
    field: tuple[str, ...] = ()


@dataclass(frozen=True)
class CampaignSpec:
    """A campaign: ``flights`` flights drawn with ``seed`` from ``layout`` (random layouts) or
    ``site`` (the user's mission), in ``environment``."""

    flights: int
    seed: int
    environment: Environment
    layout: Layout | None = None
    site: SiteStart | None = None
    source: str = "<spec>"


def _range(value: Any, where: str, lo: float = 0.0, integer: bool = False) -> tuple:
    """A number (a fixed value) or [lo, hi]."""
    values = value if isinstance(value, list) else [value]
    ok = len(values) in (1, 2) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    if ok and integer:
        ok = all(float(v).is_integer() for v in values)
    if not ok or not all(math.isfinite(v) and v >= lo for v in values) or values[-1] < values[0]:
        kind = "whole numbers" if integer else "numbers"
        raise CampaignSpecError(f"{where}: expected a number or [lo, hi] ({kind} >= {lo:g}, lo <= hi), got {value!r}")
    conv = int if integer else float
    return (conv(values[0]), conv(values[-1]))


def _choices(value: Any, where: str, allowed: Sequence[str]) -> tuple[str, ...]:
    values = value if isinstance(value, list) else [value]
    if not values or any(v not in allowed for v in values):
        raise CampaignSpecError(f"{where}: expected one of {' | '.join(allowed)} or a list of them, got {value!r}")
    return tuple(values)


def _mapping(value: Any, where: str, keys: Sequence[str]) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise CampaignSpecError(f"{where}: expected a mapping with keys {', '.join(keys)}, got {value!r}")
    unknown = [k for k in value if k not in keys]
    if unknown:
        raise CampaignSpecError(f"{where}.{unknown[0]}: unknown key; allowed keys: {', '.join(keys)}")
    return value


def load_spec(path: str | os.PathLike) -> CampaignSpec:
    """The campaign spec of a YAML file (format: ``missions/campaign_random.yaml``); raises
    :class:`CampaignSpecError` naming the file and the field."""
    name = os.fspath(path)
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise CampaignSpecError(f"{name}: cannot read the spec: {exc}") from None
    try:
        return _spec(data, Path(path))
    except CampaignSpecError as exc:
        raise CampaignSpecError(f"{name}: {exc}") from None


def _spec(data: Any, path: Path) -> CampaignSpec:
    top = _mapping(data, "(top level)", ("flights", "seed", "layout", "mission", "start", "environment"))
    flights = top.get("flights", 100)
    seed = top.get("seed", 0)
    if not (isinstance(flights, int) and flights >= 1) or isinstance(flights, bool):
        raise CampaignSpecError(f"flights: expected a whole number >= 1, got {flights!r}")
    if not (isinstance(seed, int) and seed >= 0) or isinstance(seed, bool):
        raise CampaignSpecError(f"seed: expected a whole number >= 0, got {seed!r}")
    if ("layout" in top) == ("mission" in top):
        raise CampaignSpecError("give exactly one of layout: (random layouts) or mission: FILE (your site)")
    layout = site = None
    if "layout" in top:
        if "start" in top:
            raise CampaignSpecError("start: only with mission: (a random layout starts at its own origin)")
        lm = _mapping(top["layout"], "layout", ("circle_distance_m", "circle_radius_m", "direction", "obstacle_count",
                                                "obstacle_radius_m", "speed_m_s", "altitude_m", "end", "mission"))
        d = Layout()
        layout = Layout(
            circle_distance_m=_range(lm.get("circle_distance_m", list(d.circle_distance_m)), "layout.circle_distance_m"),
            circle_radius_m=_range(lm.get("circle_radius_m", list(d.circle_radius_m)), "layout.circle_radius_m", 1e-3),
            direction=_choices(lm.get("direction", list(d.direction)), "layout.direction", DIRECTIONS),
            obstacle_count=_range(lm.get("obstacle_count", list(d.obstacle_count)), "layout.obstacle_count", 0, True),
            obstacle_radius_m=_range(lm.get("obstacle_radius_m", list(d.obstacle_radius_m)), "layout.obstacle_radius_m",
                                     1e-3),
            speed_m_s=_range(lm.get("speed_m_s", d.speed_m_s), "layout.speed_m_s", 1e-3)[0],
            altitude_m=_range(lm.get("altitude_m", d.altitude_m), "layout.altitude_m", 1e-3)[0],
            end=_mapping(lm.get("end", d.end), "layout.end", ("laps", "time_s")),
            mission=_mapping(lm.get("mission", {}), "layout.mission", ("field", "control", "vehicle", "limits", "yaw_deg")),
        )
    else:
        mission_path = top["mission"]
        if not isinstance(mission_path, str):
            raise CampaignSpecError(f"mission: expected a mission file name, got {mission_path!r}")
        target = Path(mission_path).expanduser()
        target = target if target.is_absolute() else path.parent / target
        sm = _mapping(top.get("start"), "start", ("radius_m", "box"))
        if len(sm) > 1:
            raise CampaignSpecError("start: give radius_m or box, not both")
        radius = _range(sm["radius_m"], "start.radius_m")[0] if "radius_m" in sm else None
        box = None
        if "box" in sm:
            bm = _mapping(sm["box"], "start.box", ("east_m", "north_m"))
            box = (_range(bm.get("east_m", 0.0), "start.box.east_m", -math.inf),
                   _range(bm.get("north_m", 0.0), "start.box.north_m", -math.inf))
        site = SiteStart(str(target.resolve()), radius, box)
    em = _mapping(top.get("environment"), "environment", ("wind_max_m_s", "gust_std_m_s", "gust_time_constant_s",
                                                         "sensor_noise", "fidelity", "autopilot", "field"))
    d = Environment()
    nm = _mapping(em.get("sensor_noise"), "environment.sensor_noise", NOISE_KEYS)
    environment = Environment(
        wind_max_m_s=_range(em.get("wind_max_m_s", d.wind_max_m_s), "environment.wind_max_m_s")[0],
        gust_std_m_s=_range(em.get("gust_std_m_s", list(d.gust_std_m_s)), "environment.gust_std_m_s"),
        gust_time_constant_s=_range(em.get("gust_time_constant_s", d.gust_time_constant_s),
                                    "environment.gust_time_constant_s", 1e-3)[0],
        sensor_noise=tuple(_range(nm.get(k, 0.0), f"environment.sensor_noise.{k}") for k in NOISE_KEYS),
        fidelity=_choices(em.get("fidelity", list(d.fidelity)), "environment.fidelity", FIDELITIES),
        autopilot=_choices(em.get("autopilot", list(d.autopilot)), "environment.autopilot", AUTOPILOTS),
        field=_choices(em["field"], "environment.field", VARIANTS) if "field" in em else (),
    )
    return CampaignSpec(flights, seed, environment, layout, site, os.fspath(path))


# --- drawing the flights ------------------------------------------------------------------------


@dataclass(frozen=True)
class FlightPlan:
    """One flight of a campaign: its index, the parameters drawn (plain data, for the JSONL) and the
    mission file's text."""

    index: int
    params: dict
    mission_text: str


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return options[int(rng.integers(0, len(options)))]


def _r(x: float) -> float:
    """Millimetres: the mission text is the flight, so its numbers are short and exact."""
    return round(float(x), 3)


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _random_layout(layout: Layout, rng: np.random.Generator, index: int) -> tuple[dict, dict]:
    distance = _uniform(rng, layout.circle_distance_m)
    bearing = float(rng.uniform(0.0, 2.0 * math.pi))
    radius = _uniform(rng, layout.circle_radius_m)
    direction = _pick(rng, layout.direction)
    count = int(rng.integers(layout.obstacle_count[0], layout.obstacle_count[1] + 1))
    ux, uy = math.cos(bearing), math.sin(bearing)
    half_width = radius + 2.0
    centre = (_r(distance * ux), _r(distance * uy))
    obstacles = []
    for i in range(count):
        r_obs = _uniform(rng, layout.obstacle_radius_m)
        for _ in range(50):  # keep the start clear: redraw the centre (a bounded, seeded number of times)
            along, across = float(rng.uniform(0.0, distance)), float(rng.uniform(-half_width, half_width))
            x, y = along * ux - across * uy, along * uy + across * ux
            if math.hypot(x, y) >= r_obs + START_CLEAR_M:
                obstacles.append({"name": f"o{i + 1}", "centre": {"east_m": _r(x), "north_m": _r(y)},
                                  "radius_m": _r(r_obs)})
                break
    mission = {
        "name": f"campaign_{index:05d}",
        "start": {"east_m": 0.0, "north_m": 0.0},
        "altitude_m": _r(layout.altitude_m),
        "path": {"circle": {"centre": {"east_m": centre[0], "north_m": centre[1]}, "radius_m": _r(radius),
                            "direction": direction}},
        "field": {"speed_m_s": _r(layout.speed_m_s)},
        # what the law knows of the vehicle: the built-in simulator's IRIS (as missions/paper_experiment.yaml)
        "vehicle": {"drag_per_s": 0.37, "drag_quadratic_per_m": 0.022},
        "end": dict(layout.end),
    }
    if obstacles:
        mission["obstacles"] = obstacles
    mission = _merge(mission, layout.mission)
    params = {"circle_centre_enu_m": list(centre), "circle_radius_m": _r(radius), "direction": direction,
              "obstacles": [[o["centre"]["east_m"], o["centre"]["north_m"], o["radius_m"]] for o in obstacles],
              "start_enu_m": [0.0, 0.0]}
    return mission, params


def _site_base(site: SiteStart) -> tuple[dict, tuple[float, float], dict]:
    """The user's mission as plain data (obstacle file made absolute), its start (ENU m) and its
    geometry for the failure map."""
    from companion.mission import load_mission

    mission = load_mission(site.mission_path)  # a site that does not load is the user's to fix first
    data = yaml.safe_load(Path(site.mission_path).read_text(encoding="utf-8"))
    if isinstance(data.get("obstacles"), str):
        target = Path(data["obstacles"]).expanduser()
        data["obstacles"] = str(target if target.is_absolute() else (Path(site.mission_path).parent / target).resolve())
    data.pop("simulation", None)
    data.setdefault("name", Path(site.mission_path).stem)
    geometry: dict = {"obstacles": [[o.centre_enu_m[0], o.centre_enu_m[1], o.radius_m] for o in mission.obstacles]}
    path = mission.path
    if hasattr(path, "radius_m"):
        geometry.update(circle_centre_enu_m=list(path.centre_enu_m), circle_radius_m=path.radius_m)
    return data, tuple(mission.start_enu_m), geometry


def plan_flights(spec: CampaignSpec) -> list[FlightPlan]:
    """Every flight of the campaign, drawn from the spec and its seed (see the module docstring)."""
    site_base = _site_base(spec.site) if spec.site is not None else None
    env = spec.environment
    plans = []
    for index in range(spec.flights):
        streams = [np.random.default_rng([spec.seed, index, s]) for s in range(6)]
        if spec.layout is not None:
            mission, params = _random_layout(spec.layout, streams[_LAYOUT], index)
        else:
            base, start0, geometry = site_base
            rng = streams[_START]
            if spec.site.box_m is not None:
                de, dn = _uniform(rng, spec.site.box_m[0]), _uniform(rng, spec.site.box_m[1])
            else:
                rho = (spec.site.radius_m or 0.0) * math.sqrt(float(rng.uniform()))
                phi = float(rng.uniform(0.0, 2.0 * math.pi))
                de, dn = rho * math.cos(phi), rho * math.sin(phi)
            start = [_r(start0[0] + de), _r(start0[1] + dn)]
            mission = dict(base, name=f"{base['name']}_{index:05d}", start={"east_m": start[0], "north_m": start[1]})
            params = dict(geometry, start_enu_m=start)
        rng = streams[_WIND]
        speed, heading = _uniform(rng, (0.0, env.wind_max_m_s)), float(rng.uniform(0.0, 2.0 * math.pi))
        wind = (_r(speed * math.cos(heading)), _r(speed * math.sin(heading)), 0.0)
        gust = _r(_uniform(rng, env.gust_std_m_s))
        noise = tuple(round(_uniform(streams[_NOISE], lo_hi), 5) for lo_hi in env.sensor_noise)
        rng = streams[_CHOICES]
        fidelity, autopilot = _pick(rng, env.fidelity), _pick(rng, env.autopilot)
        variant = _pick(rng, env.field) if env.field else mission.get("field", {}).get("variant", "default")
        seed = int(streams[_SEEDS].integers(0, 2**31 - 1))
        mission = _merge(mission, {"field": {"variant": variant}})
        sim = SimulationEnvironment(fidelity, autopilot, wind, gust, env.gust_time_constant_s, noise, seed)
        mission["simulation"] = sim.to_yaml_dict()
        params.update(fidelity=fidelity, autopilot=autopilot if fidelity == "autopilot" else None, field=variant,
                      wind_ned_m_s=list(wind), gust_std_m_s=gust, sensor_noise=list(noise), seed=seed)
        text = f"# flight {index} of campaign {spec.source} (seed {spec.seed})\n" + yaml.safe_dump(
            mission, sort_keys=False, default_flow_style=None)
        plans.append(FlightPlan(index, params, text))
    return plans


# --- flying -----------------------------------------------------------------------------------


def fly_plan(plan: FlightPlan) -> dict:
    """Load the flight's mission text through the mission loader and fly it (no log rows).  Returns
    a plain record: index, params, status, the loader's message when refused, figures, the track
    (east, north every ``TRACK_EVERY_S``).  Pure: the same plan gives the same record."""
    from companion.app.simulate import SimulationSetup, simulate
    from companion.mission import MissionError, load_mission

    record: dict = {"index": plan.index, "params": plan.params}
    with tempfile.TemporaryDirectory(prefix="flowpilot-campaign-") as folder:
        path = Path(folder) / f"flight_{plan.index:05d}.yaml"
        path.write_text(plan.mission_text, encoding="utf-8")
        try:
            mission = load_mission(path)
        except MissionError as exc:
            record.update(status="refused", message=str(exc).replace(str(path), path.name))
            return record
    result = simulate(mission, SimulationSetup.from_mission(mission, record_rows=False))
    report = result.report
    record.update({k: report.get(k) for k in FIGURES})
    flown = result.flown
    step = max(1, int(round(TRACK_EVERY_S * mission.control_rate_hz)))
    record["track_enu_m"] = [[round(float(e), 2), round(float(n), 2)]
                             for e, n in zip(flown["east_m"][::step], flown["north_m"][::step])]
    return record


def warm_up() -> None:
    """Compile (or load from the cache) the kernels a campaign flight calls, in both fidelities."""
    from companion.app.simulate import SimulationSetup, simulate
    from companion.core.field import CirclePath, Obstacle
    from companion.mission import EndCondition, Mission

    m = Mission(name="warm", source="<warm-up>", path=CirclePath((20.0, 0.0), 5.0),
                obstacles=(Obstacle((8.0, 0.5), 1.0, "o"),), start_enu_m=(0.0, 0.0), altitude_m=10.0,
                end=EndCondition(laps=None, time_s=0.1))
    for fidelity, autopilot in (("paper", "ardupilot"), ("autopilot", "ardupilot"), ("autopilot", "px4")):
        simulate(m, SimulationSetup(fidelity=fidelity, autopilot=autopilot, gust_std_m_s=0.5,
                                    sensor_noise=(0.01, 0.01, 0.001, 0.01), record_rows=False))


def _pool_context():
    # fork: the workers inherit the compiled kernels of this process (spawn would load them again)
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


def run_flights(
    plans: Sequence[FlightPlan],
    workers: int | None = None,
    scheduler: Any = None,
    on_done: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Fly the plans on a local process pool (``workers``; default all cores; 1: in this process)
    or on the Dask cluster at ``scheduler`` (an address, or a ``distributed.Client``); returns
    the records in index order.  ``on_done(record)`` is called as each flight finishes."""
    results: dict[int, dict] = {}

    def done(record: dict) -> None:
        results[record["index"]] = record
        if on_done is not None:
            on_done(record)

    if scheduler is not None:
        from distributed import Client
        from distributed import as_completed as dask_completed

        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        try:
            futures = client.map(fly_plan, list(plans), pure=False)
            for future in dask_completed(futures):
                done(future.result())
        finally:
            if client is not scheduler:
                client.close()
    else:
        n = workers or os.cpu_count() or 1
        warm_up()
        if n == 1:
            for plan in plans:
                done(fly_plan(plan))
        else:
            with ProcessPoolExecutor(max_workers=n, mp_context=_pool_context()) as pool:
                for future in as_completed([pool.submit(fly_plan, p) for p in plans]):
                    done(future.result())
    return [results[p.index] for p in plans]


# --- the summary ------------------------------------------------------------------------------


def _percentile(values: Iterable[float | None], q: float) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.percentile(v, q)) if v else None


def summarize(records: Sequence[dict]) -> list[tuple[str, str]]:
    """The summary table's rows (label, value).  Clearance percentiles are over the flights with
    obstacles (each flight's closest approach); speed error: the median of the flights' medians,
    the 95th percentile of their 95th percentiles, the largest of their maxima (from 10 s on)."""
    flown = [r for r in records if r["status"] != "refused"]
    count = lambda *statuses: sum(1 for r in records if r["status"] in statuses)  # noqa: E731

    def fmt(x: float | None, unit: str, digits: int = 3) -> str:
        return "-" if x is None else f"{x:.{digits}f} {unit}"

    clear = [r.get("min_clearance_m") for r in flown]
    tilt = [r.get("max_tilt_deg") for r in flown if r.get("max_tilt_deg") is not None]
    rows = [
        ("flights", str(len(records))),
        ("refused by the loader", str(count("refused"))),
        ("collisions", str(sum(1 for r in flown if r.get("collided")))),
        ("never reached the path", str(count("never_reached"))),
        ("laps not flown", str(count("laps_not_flown"))),
        ("failsafes / diverged", f"{count('failsafe')} / {count('diverged')}"),
        ("completed", f"{count('completed')} ({100.0 * count('completed') / max(1, len(records)):.1f} %)"),
        ("clearance p1 / p5 / p50", " / ".join(fmt(_percentile(clear, q), "m") for q in (1, 5, 50))),
        ("speed error p50 / p95 / max", " / ".join((
            fmt(_percentile((r.get("speed_error_p50_after_10s_m_s") for r in flown), 50), "m/s"),
            fmt(_percentile((r.get("speed_error_p95_after_10s_m_s") for r in flown), 95), "m/s"),
            fmt(_percentile((r.get("speed_error_max_after_10s_m_s") for r in flown), 100), "m/s")))),
        ("max tilt", fmt(max(tilt) if tilt else None, "deg", 1)),
    ]
    # failed / flown by the share of the lean limit the start's hold took (the airframe's margin in the wind)
    lo, hi = HOLD_SHARE_BANDS
    bands = ((f"< {lo:.0%}", lambda s: s < lo), (f"{lo:.0%}-{hi:.0%}", lambda s: lo <= s < hi),
             (f">= {hi:.0%}", lambda s: s >= hi))
    shared = [r for r in flown if r.get("hold_lean_share") is not None]
    rows.append(("failed by hold share", " | ".join(
        f"{sum(1 for r in shared if ok(r['hold_lean_share']) and r['status'] != 'completed')} / "
        f"{sum(1 for r in shared if ok(r['hold_lean_share']))} ({band})" for band, ok in bands)))
    return rows


def format_table(rows: Sequence[tuple[str, str]]) -> str:
    width = max(len(label) for label, _ in rows)
    return "".join(f"  {label:<{width}}  {value}\n" for label, value in rows)


# --- plots --------------------------------------------------------------------------------------


def _draw_flight(ax, record: dict) -> None:
    from matplotlib.patches import Circle

    p = record["params"]
    if "circle_centre_enu_m" in p:
        ax.add_patch(Circle(p["circle_centre_enu_m"], p["circle_radius_m"], fill=False, color="tab:blue", lw=1.0))
    for x, y, r in p.get("obstacles", []):
        ax.add_patch(Circle((x, y), r, color="tab:red", alpha=0.45, lw=0))
    track = np.asarray(record.get("track_enu_m") or np.zeros((0, 2)))
    if len(track):
        ax.plot(track[:, 0], track[:, 1], color="k", lw=0.7)
    ax.plot(*p["start_enu_m"], marker="^", color="tab:green", ms=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"#{record['index']} {record['status']}", fontsize=7)
    ax.tick_params(labelsize=5)


def write_plots(records: Sequence[dict], out: Path) -> list[Path]:
    """``clearance.png`` and ``failures.png`` in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    clear = [r["min_clearance_m"] for r in records if r.get("min_clearance_m") is not None]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    if clear:
        ax.hist(clear, bins=40, color="tab:blue")
    ax.axvline(0.0, color="tab:red", lw=1.0)
    ax.set_xlabel("closest approach to an obstacle's wall per flight (m); < 0: collision")
    ax.set_ylabel("flights")
    ax.set_title(f"clearance, {len(clear)} flights with obstacles")
    fig.tight_layout()
    written.append(out / "clearance.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    failures = [r for r in records if r["status"] != "completed"][:FAILURE_MAP_MAX]
    cols = max(1, min(4, len(failures)))
    rows = max(1, math.ceil(len(failures) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, record in zip(axes.ravel(), failures):
        ax.set_axis_on()
        _draw_flight(ax, record)
    if not failures:
        axes[0, 0].text(0.5, 0.5, "no failures", ha="center", va="center")
    fig.suptitle(f"failures ({sum(1 for r in records if r['status'] != 'completed')}; first {len(failures)} shown)",
                 fontsize=9)
    fig.tight_layout()
    written.append(out / "failures.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    return written


# --- the whole campaign -------------------------------------------------------------------------


def jsonl_line(record: dict) -> str:
    """A flight's JSONL line (the track is left out: it is in the failure map)."""
    return json.dumps({k: v for k, v in record.items() if k != "track_enu_m"}, sort_keys=True)


def run_campaign(
    spec: CampaignSpec,
    out: str | os.PathLike,
    workers: int | None = None,
    scheduler: Any = None,
    progress: bool = True,
    stream=None,
) -> list[dict]:
    """Plan, fly and write a campaign (see the module docstring); returns the records.  The
    progress bar goes to ``stream`` (stderr unless told)."""
    from tqdm import tqdm

    stream = sys.stderr if stream is None else stream

    out = Path(out)
    failures = out / "failures"
    failures.mkdir(parents=True, exist_ok=True)
    for old in failures.glob("flight_*.yaml"):  # a previous run's failures into the same folder
        old.unlink()
    plans = plan_flights(spec)
    bar = tqdm(total=len(plans), unit="flight", file=stream, disable=not progress, dynamic_ncols=True)
    try:
        records = run_flights(plans, workers, scheduler, on_done=lambda r: bar.update(1))
    finally:
        bar.close()
    for plan, record in zip(plans, records):
        if record["status"] != "completed":
            name = f"flight_{plan.index:05d}_{record['status']}.yaml"
            (failures / name).write_text(plan.mission_text, encoding="utf-8")
            record["replay"] = str(Path("failures") / name)
    (out / "flights.jsonl").write_text("".join(jsonl_line(r) + "\n" for r in records), encoding="utf-8")
    (out / "summary.txt").write_text(format_table(summarize(records)), encoding="utf-8")
    write_plots(records, out)
    return records
