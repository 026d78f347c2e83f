"""Room kinds of generator v2 (``v2``, and v3 through it): what a room is for. The kind picks the
room's furniture (``furniture_v2.library``), its materials (``palette_v2``: wet rooms get
tiles), whether it gets windows and a rug, and whether it may join a neighbour without a
wall (open plan).

Generator v1 (``v1``) keeps its own strings: its output is frozen byte for byte.
"""

from __future__ import annotations

import enum


class RoomKind(enum.StrEnum):
    """A v2 room's kind; members compare equal to, and format as, their names (room names
    such as ``kitchen-0-3`` are built from them)."""

    UNASSIGNED = ""
    """a plan rectangle before v2's planner gives it a kind"""
    CORRIDOR = "corridor"
    LIVING = "living"
    HALL = "hall"
    KITCHEN = "kitchen"
    DINING = "dining"
    BEDROOM = "bedroom"
    BATHROOM = "bathroom"
    OFFICE = "office"
    OPEN_OFFICE = "open_office"
    MEETING = "meeting"
    STORAGE = "storage"


#: kinds that may join without a wall (open plan)
OPEN_KINDS = (RoomKind.LIVING, RoomKind.KITCHEN, RoomKind.DINING, RoomKind.HALL, RoomKind.OPEN_OFFICE,
              RoomKind.CORRIDOR)
#: kinds whose floors and walls draw from the wet families (tiles, stone)
WET_KINDS = (RoomKind.BATHROOM, RoomKind.KITCHEN)
#: kinds that get no windows
WINDOWLESS_KINDS = (RoomKind.CORRIDOR, RoomKind.STORAGE)
#: kinds that may get a rug
RUG_KINDS = (RoomKind.LIVING, RoomKind.BEDROOM, RoomKind.HALL, RoomKind.DINING, RoomKind.OFFICE)
#: the kinds handed out, in this order after a permutation of all but the first, to the rooms
#: between the largest and the smallest (the bathroom): an office's and a home's
OFFICE_ROOMS = (RoomKind.MEETING, RoomKind.OFFICE, RoomKind.KITCHEN, RoomKind.OFFICE, RoomKind.STORAGE,
                RoomKind.OFFICE, RoomKind.MEETING, RoomKind.OFFICE)
HOME_ROOMS = (RoomKind.KITCHEN, RoomKind.BEDROOM, RoomKind.DINING, RoomKind.BEDROOM, RoomKind.OFFICE,
              RoomKind.BEDROOM, RoomKind.STORAGE, RoomKind.HALL, RoomKind.BEDROOM, RoomKind.OFFICE)
