"""pixnav_data.sim.procgen: the procedural apartments, each generator version standing alone.

``procedural`` maps specs and recorded ids to a version and is the one way in. ``v1`` is
frozen (benchmark files and shipped checkpoints name its apartments) and only ``procedural``
imports it; ``v2`` plans, furnishes and meshes (``room_kinds``, ``furniture_v2``,
``palette_v2``), ``v3`` is v2's planner in ``palette_v3``'s looks. ``primitives`` (boxes, walls,
the mesh builder, test rooms) and ``textures`` are the layer every version draws with.
"""
