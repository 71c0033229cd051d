"""The task specs are light: importing facet0_sim.tasks in a fresh interpreter loads no mujoco, pinocchio, rclpy or
torch."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("mujoco", "pinocchio", "rclpy", "torch")

# Printed by the fresh interpreter: which heavy modules the import loaded, and every task's chain.
SCRIPT = f"""
import json, sys
from facet0_sim.tasks import DEFAULT_PARAMS, LAYOUTS, TASKS
chains = {{name: [[g.verb, list(g.force_axes), g.f_max, g.task_frame] for g in TASKS.get(name).subgoals]
          for name in TASKS}}
print(json.dumps({{
    "loaded": [m for m in {HEAVY!r} if m in sys.modules],
    "chains": chains,
    "instructions": {{name: TASKS.get(name).instruction for name in TASKS}},
    "clearance_mm": {{name: TASKS.get(name).clearance_mm for name in TASKS}},
    "layouts": sorted(LAYOUTS),
    "default_params": sorted(DEFAULT_PARAMS),
}}))
"""

VERB_CHAINS = {
    "ram": ["pick", "hold", "align", "place", "press"],
    "cpu": ["pick", "hold", "rotate", "align", "place", "push", "press"],
    "disk": ["pick", "hold", "align", "place"],
    "gpu": ["pick", "rotate", "align", "place", "press"],
    "lever": ["press", "press"],
}


def _run_fresh() -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(REPO_ROOT), os.environ.get("PYTHONPATH")))))
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60, env=env,
                          cwd=REPO_ROOT)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_task_specs_load_without_mujoco_pinocchio_rclpy_or_torch() -> None:
    result = _run_fresh()
    assert result["loaded"] == [], f"import facet0_sim.tasks loaded {result['loaded']}"
    assert sorted(result["chains"]) == sorted(VERB_CHAINS)
    assert result["layouts"] == result["default_params"] == sorted(VERB_CHAINS)
    for name, verbs in VERB_CHAINS.items():
        chain = result["chains"][name]
        assert [verb for verb, *_ in chain] == verbs, name
        assert result["instructions"][name] and 0.0 < result["clearance_mm"][name] <= 5.0
        for verb, force_axes, f_max, task_frame in chain:
            # contact-critical sub-goals regulate force along the insertion axis of a task frame
            contact = verb in ("align", "place", "push", "press")
            assert force_axes == (["z"] if contact else []), (name, verb)
            assert (task_frame != "world") == contact, (name, verb)
            assert 0.0 < f_max <= 500.0
