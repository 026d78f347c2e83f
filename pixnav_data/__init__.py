"""pixnav_data: the simulator (scenes, RGB-D rendering, navmesh, geodesics, agent,
SPF oracle) and the generator of balanced pixel-goal episodes in MCAP shards.

Data flows one way: scene -> simulator -> episodes -> shards -> loader. This
package imports neither ``pixnav_models`` nor ``pixnav_bench``.
"""

__version__ = "0.1.0"
GENERATOR_VERSION = "pixnav-gen/0.2.0"
