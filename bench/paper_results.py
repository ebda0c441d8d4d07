"""The paper's scenarios flown offline, as the tables in the README.

    python bench/paper_results.py            # markdown tables on stdout
    python bench/paper_results.py --json     # the same figures as JSON

Each row is one ``companion simulate`` run of a shipped mission with the named overrides:
fidelity (paper / autopilot), field (published / default), law (published: no disturbance
observer / default), saturators (3 / 4).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from companion.core.field import FieldOptions  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from companion.app.simulate import SimulationSetup, law_overrides, simulate  # noqa: E402

FIELDS = {"published": FieldOptions.published(), "default": None}


def run(mission_name: str, fidelity: str, field: str = "default", law: str = "default", saturators: int | None = None) -> dict:
    mission = load_mission(ROOT / "missions" / f"{mission_name}.yaml")
    setup = SimulationSetup(
        fidelity=fidelity,
        field_options=FIELDS[field],
        **law_overrides(law),
        saturators=saturators,
    )
    report = simulate(mission, setup).report
    return {"mission": mission_name, "fidelity": fidelity, "field": field, "law": law,
            "saturators": report["saturators"], **report}


def _cell(value) -> str:
    if value is None:
        return "never"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
    head = "| " + " | ".join(title for _, title in columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(_cell(r.get(k)) for k, _ in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])


SETUP = [("fidelity", "fidelity"), ("field", "field"), ("law", "law"), ("saturators", "sat.")]
CONVERGENCE = [
    ("t_velocity_converged_s", "speed err. first < 0.01 (s)"),
    ("t_velocity_settled_s", "< 0.01 from (s)"),
    ("max_speed_error_after_settled_m_s", "largest after (m/s)"),
    ("t_path_within_0_5m_s", "within 0.5 m from (s)"),
    ("t_path_settled_s", "within 0.05 m from (s)"),
    ("final_speed_m_s", "final speed (m/s)"),
    ("max_tilt_deg", "max tilt (deg)"),
]
OBSTACLES = [("min_clearance_m", "clearance (m)"), ("collided", "collided"), ("status", "status")]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    sections = {
        "paper_circle": [
            run("paper_circle", "paper", law="published", saturators=3),
            run("paper_circle", "paper", law="published", saturators=4),
            run("paper_circle", "paper"),
            run("paper_circle", "autopilot", law="published"),
            run("paper_circle", "autopilot"),
            run("paper_circle", "autopilot", saturators=4),
        ],
        "paper_obstacles": [
            run("paper_obstacles", "paper", field="published", law="published"),
            run("paper_obstacles", "paper", field="published"),
            run("paper_obstacles", "paper"),
            run("paper_obstacles", "autopilot", field="published"),
            run("paper_obstacles", "autopilot"),
        ],
        "paper_experiment": [
            run("paper_experiment", "paper", field="published"),
            run("paper_experiment", "paper"),
            run("paper_experiment", "autopilot", field="published"),
            run("paper_experiment", "autopilot"),
        ],
    }
    if args.json:
        print(json.dumps(sections, indent=2))
        return 0
    for name, rows in sections.items():
        columns = SETUP + CONVERGENCE + (OBSTACLES if name != "paper_circle" else [])
        print(f"### {name}\n\n{table(rows, columns)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
