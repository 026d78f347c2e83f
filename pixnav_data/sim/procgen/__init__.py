"""pixnav_data.sim.procgen: the procedural apartments, each generator version standing alone.

``procedural`` maps specs and recorded ids to a version: the rest of the toolkit reaches a
generator through it, and it is the only module that imports ``v1``. ``v1`` is frozen
(benchmark files and shipped checkpoints name its apartments) and imports no other
version's code; ``v2`` plans, furnishes and meshes with the pieces of
``plan_parts`` (rooms, openings, the stair, furniture placement), ``room_kinds``,
``furniture_v2`` and ``palette_v2``; ``v3`` is v2's planner in ``palette_v3``'s looks.
``primitives`` (boxes, walls, the mesh builder, test rooms) and ``textures`` are the layer
every version draws with.
"""
