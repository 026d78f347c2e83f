"""pixnav_data.sim: the simulator as a public API (DESIGN §1, §6): scene in, observations out.

Scenes and their specs (``scenes``; mesh files read by ``meshload``; procedural apartments
in ``procgen``, reached through ``procgen.procedural``), the in-memory mesh (``mesh``), the camera and the RGB-D
renderer (``camera``, ``render``), the walkable grid and its geodesics (``navmesh``,
``geodesic``), the agent and its six actions (``agent``), Habitat's shortest-path
follower (``oracle``), scene QA (``sceneqa``), settings and tolerances (``config``)
and errors (``errors``); ``Simulator`` puts one scene behind one object.

Nothing here imports the dataset modules of ``pixnav_data``, nor ``pixnav_models``
or ``pixnav_bench``: the dataset and the benchmark import the simulator, never the
reverse.
"""

__all__ = ["Action", "AgentState", "Observations", "SimConfig", "Simulator"]

#: public names -> the module defining them, imported on first use: ``pixnav_data.sim.config``
#: (and through it the shard reader) must stay importable without Open3D and trimesh
_LAZY = {"Simulator": "simulator", "Observations": "simulator", "AgentState": "agent",
         "Action": "config", "SimConfig": "config"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
