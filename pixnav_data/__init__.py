"""pixnav_data: the simulator (``pixnav_data.sim``: scenes, RGB-D rendering, navmesh,
geodesics, agent, SPF oracle, behind ``pixnav_data.sim.Simulator``) and, around it, the
generator of balanced pixel-goal episodes in MCAP shards and their loader.

Data flows one way: scene -> simulator -> episodes -> shards -> loader. The dataset modules
import the simulator, never the reverse; this package imports neither ``pixnav_models`` nor
``pixnav_bench``.
"""

__version__ = "0.1.0"
GENERATOR_VERSION = "pixnav-gen/0.3.0"
"""this generator; 0.3.0 added the lazy goal draw (``sampler_stream``), whose bytes differ for a seed
(the full-view stream's records keep 0.2.0: ``sampler_stream.generator_version``)"""
DEFAULT_HISTORY = 64
"""K, the frames of history a model sees unless told otherwise (the paper's 64-step window):
the loader's window, ``PolicyConfig.history`` and what a result records for a registry model"""
