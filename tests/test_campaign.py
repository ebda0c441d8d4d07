"""``companion campaign``: randomized flights drawn from a spec, flown through the mission loader and
``simulate``, the same records whatever the executor, and failures that replay exactly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from companion.app.campaign import (
    CampaignSpecError,
    fly_plan,
    jsonl_line,
    load_spec,
    plan_flights,
    run_flights,
)
from companion.app.cli import main
from companion.mission import load_mission

REPO = Path(__file__).resolve().parent.parent

# Six short flights (12 s each) of every kind: paper and autopilot fidelity, both autopilots, both
# fields, wind, gusts and noise.  Circles 8-30 m away: one (flight 3) is 26.2 m from the start (the
# centre's distance minus the radius), more than 12 s at 2 m/s, so the campaign has a failure.
SPEC = """
flights: 6
seed: 7
layout:
  circle_distance_m: [8, 30]
  circle_radius_m: [3, 4]
  obstacle_count: [0, 3]
  obstacle_radius_m: [0.2, 1.5]
  end: {time_s: 12}
environment:
  wind_max_m_s: 3
  gust_std_m_s: [0, 0.5]
  sensor_noise: {pos_std_m: [0, 0.02], rate_std_rad_s: 0.01}
  fidelity: [paper, autopilot]
  autopilot: [ardupilot, px4]
  field: [default, published]
"""


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "spec.yaml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def campaign(spec_file, tmp_path_factory):
    """The spec run by ``companion campaign`` on a pool of two workers: (output folder, stdout)."""
    out = tmp_path_factory.mktemp("campaign")
    import io
    import contextlib

    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        rc = main(["campaign", str(spec_file), "--out", str(out), "--workers", "2", "-q"])
    return out, stdout.getvalue(), rc


def records_of(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "flights.jsonl").read_text().splitlines()]


def test_flights_are_drawn_from_the_spec_and_its_seed_alone(spec_file):
    spec = load_spec(spec_file)
    plans = plan_flights(spec)
    assert [p.index for p in plans] == list(range(6))
    assert [p.mission_text for p in plans] == [p.mission_text for p in plan_flights(spec)]
    for p in plans:
        q = p.params
        assert 8.0 <= math.hypot(*q["circle_centre_enu_m"]) <= 30.0 + 1e-3 and 3.0 <= q["circle_radius_m"] <= 4.0
        assert len(q["obstacles"]) <= 3 and all(0.2 <= r <= 1.5 and math.hypot(x, y) >= r + 1.0 for x, y, r in q["obstacles"])
        assert math.hypot(*q["wind_ned_m_s"][:2]) <= 3.0 + 1e-3 and q["sensor_noise"][3] == 0.01
    assert {p.params["fidelity"] for p in plans} == {"paper", "autopilot"}
    # another field variant: the same layouts, winds and seeds (each group draws from its own stream)
    published = plan_flights(load_spec_text(spec_file, SPEC.replace("[default, published]", "[published]")))
    for a, b in zip(plans, published):
        assert b.params["field"] == "published"
        assert {k: v for k, v in a.params.items() if k != "field"} == {k: v for k, v in b.params.items() if k != "field"}


def load_spec_text(beside: Path, text: str):
    path = beside.parent / "other.yaml"
    path.write_text(text)
    return load_spec(path)


def test_a_bad_spec_is_named_with_its_field(tmp_path):
    with pytest.raises(CampaignSpecError, match=r"other\.yaml: layout\.obstacle_radius_m"):
        load_spec_text(tmp_path / "spec.yaml", SPEC.replace("[0.2, 1.5]", "[2, 1]"))
    with pytest.raises(CampaignSpecError, match="environment.autopilot"):
        load_spec_text(tmp_path / "spec.yaml", SPEC.replace("[ardupilot, px4]", "[inav]"))
    with pytest.raises(CampaignSpecError, match="exactly one of layout"):
        load_spec_text(tmp_path / "spec.yaml", SPEC + "mission: x.yaml\n")


def test_a_layout_the_loader_refuses_is_recorded_with_its_message(tmp_path):
    """A site campaign of paper_experiment whose start box lies inside its obstacle at (4, 4): every
    flight is refused by the mission loader, with the loader's message, and none is dropped."""
    spec = tmp_path / "site.yaml"
    spec.write_text(f"flights: 2\nseed: 1\nmission: {REPO / 'missions' / 'paper_experiment.yaml'}\n"
                    "start: {box: {east_m: [3.5, 4.5], north_m: [3.5, 4.5]}}\n")
    plans = plan_flights(load_spec(spec))
    records = [fly_plan(p) for p in plans]
    assert [r["status"] for r in records] == ["refused", "refused"]
    assert all("start" in r["message"] and "inside" in r["message"] for r in records)
    assert all(3.5 <= s <= 4.5 for r in records for s in r["params"]["start_enu_m"])


def test_the_campaign_writes_its_table_plots_jsonl_and_failures(campaign):
    out, stdout, rc = campaign
    records = records_of(out)
    assert [r["index"] for r in records] == list(range(6))
    statuses = [r["status"] for r in records]
    far = [r for r in records if math.hypot(*r["params"]["circle_centre_enu_m"]) - r["params"]["circle_radius_m"] > 25.5]
    assert far and all(r["status"] == "never_reached" for r in far)  # 12 s at 2 m/s cannot get there
    failures = [r for r in records if r["status"] != "completed"]
    assert rc == 1 and len(list((out / "failures").glob("*.yaml"))) == len(failures)
    assert all((out / r["replay"]).is_file() for r in failures)
    for label in ("flights", "collisions", "never reached the path", "laps not flown", "completed",
                  "clearance p1 / p5 / p50", "speed error p50 / p95 / max", "max tilt", "failsafes / diverged"):
        assert label in stdout
    assert f"never reached the path       {statuses.count('never_reached')}" in stdout
    assert (out / "summary.txt").read_text() in stdout
    # failures by the share of the lean limit the start's hold took, the bands adding up to the flights
    flown = [r for r in records if r["status"] != "refused"]
    assert all(0.0 <= r["hold_lean_share"] < 1.0 for r in flown) and any(r["hold_lean_share"] > 0.0 for r in flown)
    row = next(line for line in stdout.splitlines() if line.strip().startswith("failed by hold share"))
    bands = [tuple(int(x) for x in part.split("(")[0].split("/")) for part in row.split("share")[1].split("|")]
    assert len(bands) == 3 and sum(n for _, n in bands) == len(flown)
    assert sum(f for f, _ in bands) == sum(1 for r in flown if r["status"] != "completed")
    for png in ("clearance.png", "failures.png"):
        assert (out / png).stat().st_size > 5_000


def test_the_records_are_the_same_on_one_worker_two_workers_and_a_dask_cluster(campaign, spec_file):
    from distributed import Client, LocalCluster

    out, _, _ = campaign
    two_workers = (out / "flights.jsonl").read_text().splitlines()
    plans = plan_flights(load_spec(spec_file))
    one = run_flights(plans, workers=1)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        dask = run_flights(plans, scheduler=client)
    for i, line in enumerate(two_workers):
        replay = json.loads(line).pop("replay", None)
        for record in (one[i], dask[i]):
            if replay is not None:
                record["replay"] = replay
            assert jsonl_line(record) == line


def test_a_saved_failure_replays_exactly_with_companion_simulate(campaign, tmp_path):
    out, _, _ = campaign
    failure = next(r for r in records_of(out) if r["status"] != "completed")
    mission = load_mission(out / failure["replay"])
    assert mission.simulation is not None and mission.simulation.seed == failure["params"]["seed"]
    assert mission.start_enu_m == tuple(failure["params"]["start_enu_m"])
    report = tmp_path / "replay.json"
    assert main(["simulate", str(out / failure["replay"]), "--report", str(report)]) == 0
    replayed = json.loads(report.read_text())
    for key in ("status", "min_clearance_m", "max_tilt_deg", "duration_s", "laps", "speed_error_p95_after_10s_m_s",
                "final_path_error_m", "max_speed_m_s", "t_path_reached_s"):
        assert replayed[key] == failure[key], key
    assert replayed["fidelity"] == failure["params"]["fidelity"] and replayed["seed"] == failure["params"]["seed"]
