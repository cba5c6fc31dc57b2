"""The node graph of one run as a table: which processes start, with which parameters.

``nsb-transport launch`` (``nsb_ros.launch``) turns each row into a command line of this
interpreter, ``launch/nsb_transport.launch.py`` into a ``launch_ros`` ``Node`` of the installed
package; both build their graph from ``graph_nodes`` alone, so the two start the same processes
with the same parameters (``test/test_launch_table.py``). Imports no ROS.

Rows: the simulator ``/sim`` (started last: it waits for the others), the controller, one
adaptation node per vehicle (namespace ``/uav{i}``) or all of them in one process, and the
recorder: in the simulator's process (``record_bag_dir``) or as a process of its own. Every node
takes the run's id (``run_id``) and lives under the run's namespace ``/run_<id>``
(``nsb_ros.run_id``: the controller is ``/run_<id>/controller``, vehicle 1's adaptation node
``/run_<id>/uav1/adaptation``; the topics are absolute, the same for every run). The
recorder takes ``live_port`` (0: off): the live view of ``nsb_transport.live`` on that port, fed
by the bag writer.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from nsb_ros.run_id import run_namespace

PACKAGE = "nsb_transport"
# The recorder is on no critical path (its subscriptions keep their queue): on a small machine
# it should take the cores only when the simulator and the adaptation nodes wait.
RECORDER_NICE = 10


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph: ``name`` the full name of its node without the run's namespace
    (``/uav1/adaptation``; a composed adaptation process ``/adaptation``), also its process's
    label, ``module`` whose ``main()`` it runs (console script ``executable`` of the package),
    ``namespace`` it runs in (the run's, ``/run_<id>/uav1``), its ROS ``parameters``,
    ``arguments`` before ``--ros-args``, and the scheduling niceness ``nice`` it gets."""

    name: str
    module: str
    executable: str
    parameters: Mapping[str, object] = field(default_factory=dict)
    namespace: str = ""
    arguments: tuple[str, ...] = ()
    nice: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "parameters", MappingProxyType(dict(self.parameters)))


def graph_nodes(
    scenario_path: Path | str,
    run_dir: Path | str,
    n_vehicles: int,
    *,
    mode: str = "lockstep",
    compose_adaptation: bool = False,
    duration_s: float | None = None,
    record: bool = True,
    separate_recorder: bool = False,
    recorder_nice: int = RECORDER_NICE,
    live_port: int = 0,
    sim_params: Mapping[str, object] | None = None,
    run_id: str = "",
) -> list[NodeSpec]:
    """Every process of the graph of ``scenario_path`` (``n_vehicles`` vehicles) writing its run
    directory ``run_dir`` (summary.json by the simulator, the bag in ``run_dir/bag``), the
    simulator last; ``sim_params`` are added to the simulator's. ``live_port`` > 0: the recorder
    serves the live view on it (needs ``record``). ``run_id``: the run's id ("": no id, the
    nodes in the root namespace)."""
    if live_port and not record:
        raise ValueError("a live view needs the recorder: live_port is set with record off")
    if not 0 <= int(live_port) <= 65535:
        raise ValueError(f"live_port must be a TCP port in 0..65535 (0: off), got {live_port}")
    run_dir = Path(run_dir)
    run_ns = run_namespace(run_id)
    common = {"scenario": str(Path(scenario_path).resolve()), "mode": mode, "run_id": run_id}
    vehicles = range(1, n_vehicles + 1)
    live = {"live_port": int(live_port)} if live_port else {}
    nodes = []
    if record and separate_recorder:
        recorder = {
            "bag_dir": str(run_dir / "bag"), "n_vehicles": n_vehicles, "use_sim_time": True, "run_id": run_id,
            **live,
        }  # fmt: skip
        nodes.append(
            NodeSpec(
                "/recorder",
                "nsb_ros.recorder",
                "recorder_node",
                recorder,
                namespace=run_ns,
                nice=recorder_nice,
            )
        )
    nodes.append(
        NodeSpec(
            "/controller", "controller_node.controller_node", "controller_node", common, namespace=run_ns
        )
    )
    if compose_adaptation:
        nodes.append(
            NodeSpec(
                "/adaptation",
                "adaptation_node.adaptation_node",
                "adaptation_node",
                common,
                arguments=("--compose", ",".join(str(i) for i in vehicles))
                + (("--namespace", run_ns) if run_ns else ()),
            )
        )
    else:
        nodes += [
            NodeSpec(
                f"/uav{i}/adaptation",
                "adaptation_node.adaptation_node",
                "adaptation_node",
                common,
                namespace=f"{run_ns}/uav{i}",
            )
            for i in vehicles
        ]
    sim = {
        **common,
        "run_dir": str(run_dir),
        "wait_for_nodes": [
            run_ns + name
            for name in ["/controller", *(f"/uav{i}/adaptation" for i in vehicles)]
            + (["/recorder"] if record else [])
        ],
        "duration_s": float(duration_s or 0.0),
    }
    if record and not separate_recorder:
        # The in-process recorder reads the process's parameters: live_port reaches it there.
        sim |= {"record_bag_dir": str(run_dir / "bag"), **live}
    sim |= sim_params or {}
    nodes.append(NodeSpec("/sim", "sim_node.sim_node", "sim_node", sim, namespace=run_ns))
    return nodes
