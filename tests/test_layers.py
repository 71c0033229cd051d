"""The layers import downward only (docs/architecture.md): checked on every import statement of the source."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("msg_schemas", "facet0_sim", "facet0_ros", "facet0_policy")
HEAVY = ("rclpy", "rosidl_runtime_py", "diagnostic_msgs", "sensor_msgs", "mujoco", "pinocchio", "torch")

# Layer 1: what the learned code, the dataset tools and the nodes share (msg_schemas: all of it).
BASE = (
    "facet0_sim.tasks", "facet0_sim.tasks.spec", "facet0_sim.tasks.layout", "facet0_sim.tasks.params",
    "facet0_sim.registry", "facet0_sim.devices.interfaces", "facet0_sim.devices.backends",
    "facet0_sim.devices.faults", "facet0_sim.gripper",
    "msg_schemas", "msg_schemas.wire", "msg_schemas.contract", "msg_schemas.share", "msg_schemas.params",
    "facet0_policy.interface",
)
BASE_MAY_IMPORT = ("numpy", "yaml", "mcap")


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module an import statement of ``path`` names, at any depth (function-local ones too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    package = module_name(path).rsplit(".", 0 if path.name == "__init__.py" else 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)  # `from pkg import module`
    return names


def source_modules() -> dict[str, set[str]]:
    return {module_name(path): imports_of(path)
            for package in PACKAGES for path in sorted((REPO / package).rglob("*.py"))}


MODULES = source_modules()


def within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def violations(rule: callable) -> list[str]:
    return sorted(f"{module} imports {target}" for module, targets in MODULES.items()
                  for target in targets if rule(module, target))


def is_base(module: str) -> bool:
    return within(module, BASE)


def test_the_base_imports_only_the_base_numpy_yaml_and_mcap() -> None:
    def rule(module: str, target: str) -> bool:
        first = target.split(".")[0]
        if not is_base(module) or first not in PACKAGES + HEAVY:
            return False
        return first in HEAVY or not (is_base(target) or target in MODULES and is_base(target))
    assert violations(rule) == []


def test_the_sim_never_imports_ros_torch_or_the_runtime() -> None:
    assert violations(lambda m, t: m.startswith("facet0_sim") and within(
        t, ("rclpy", "torch", "facet0_ros", "facet0_policy"))) == []


def test_the_learned_code_never_imports_rclpy_mujoco_the_runtime_or_the_sim_beyond_the_base() -> None:
    def rule(module: str, target: str) -> bool:
        if not module.startswith("facet0_policy"):
            return False
        if within(target, ("rclpy", "mujoco", "pinocchio", "facet0_ros")):
            return True
        return within(target, ("facet0_sim",)) and not is_base(target)
    assert violations(rule) == []


def test_no_two_modules_import_each_other() -> None:
    pairs = sorted(f"{module} <-> {target}" for module, targets in MODULES.items() for target in targets
                   if module < target and module in MODULES.get(target, ()))
    assert pairs == []


def test_the_runtime_package_keeps_at_most_ten_modules_at_its_top() -> None:
    top = sorted(path.name for path in (REPO / "facet0_ros").glob("*.py"))
    assert len(top) <= 10, top


def test_nodes_import_wire_and_cores_never_another_node() -> None:
    assert violations(lambda m, t: m.startswith("facet0_ros.nodes.") and t.startswith("facet0_ros.nodes.")
                      and t != m) == []


def test_bag_and_topic_tools_do_not_import_each_other() -> None:
    assert violations(lambda m, t: (m.startswith("facet0_ros.bag") and t.startswith("facet0_ros.topic_tools"))
                      or (m.startswith("facet0_ros.topic_tools") and t.startswith("facet0_ros.bag"))) == []


def test_the_rules_see_real_imports() -> None:
    """The checks above would pass on an empty graph: make sure they read the actual source."""
    assert "msg_schemas.wire" in MODULES["facet0_ros.nodes.safety_operator_node"]
    assert "rclpy.lifecycle" in MODULES["facet0_ros.plumbing.lifecycle"]
    assert "facet0_ros.commands.cell_check" in MODULES["facet0_ros.commands.evaluate"]
    assert "facet0_ros.cores.safety_operator" in MODULES["facet0_ros.nodes.safety_operator_node"]
    assert within("facet0_sim.tasks.spec", BASE) and not is_base("facet0_sim.fixtures")


@pytest.mark.parametrize("module", BASE)
def test_importing_a_base_module_loads_no_ros_mujoco_or_torch(module: str) -> None:
    probe = f"import json, sys, {module}; print(json.dumps(sorted(sys.modules)))"
    loaded = json.loads(subprocess.run([sys.executable, "-c", probe], cwd=REPO, check=True,
                                       capture_output=True, text=True).stdout)
    assert [name for name in loaded if name.split(".")[0] in HEAVY] == []


# The dataset tools (layer 2): torch only in the loader, never rclpy, ROS messages, mujoco or pinocchio.
DATA = ("facet0_policy.data", "facet0_policy.data.bag", "facet0_policy.data.sampling", "facet0_policy.data.store",
        "facet0_policy.data.build", "facet0_policy.data.info", "facet0_policy.data.transforms",
        "facet0_policy.data.cli", "facet0_policy.data.loader", "facet0_policy.data.privileged",
        "facet0_policy.data.learnability")


@pytest.mark.parametrize("module", DATA)
def test_importing_a_dataset_module_loads_no_ros_mujoco_or_pinocchio(module: str) -> None:
    probe = f"import json, sys, {module}; print(json.dumps(sorted(sys.modules)))"
    loaded = json.loads(subprocess.run([sys.executable, "-c", probe], cwd=REPO, check=True,
                                       capture_output=True, text=True).stdout)
    allowed = ("torch",) if module == "facet0_policy.data.loader" else ()
    assert [name for name in loaded if name.split(".")[0] in HEAVY and name.split(".")[0] not in allowed] == []
    assert all(m in MODULES for m in DATA)  # the static rules above read these modules too


# Each node's pure core, and the plain-Python loop that drives them: no rclpy (ROS message packages are fine).
CORES = tuple(sorted(m for m in MODULES if m.startswith("facet0_ros.cores."))) + ("facet0_ros.cell_loop",)


def test_every_node_module_has_its_core() -> None:
    nodes = {m.rsplit(".", 1)[1].removesuffix("_node") for m in MODULES if m.startswith("facet0_ros.nodes.")}
    assert nodes and nodes <= {m.rsplit(".", 1)[1] for m in CORES}


@pytest.mark.parametrize("module", CORES)
def test_importing_a_core_loads_no_rclpy(module: str) -> None:
    probe = f"import json, sys, {module}; print(json.dumps(sorted(sys.modules)))"
    loaded = json.loads(subprocess.run([sys.executable, "-c", probe], cwd=REPO, check=True,
                                       capture_output=True, text=True).stdout)
    assert [name for name in loaded if within(name, ("rclpy",))] == []
