"""The in-memory scene: one triangle soup in the world frame with its appearance.

Every loader (glTF/GLB, OBJ, PLY, procedural apartments) produces a
``SceneMesh``; the renderer, the navmesh and the agent consume it. World frame:
Y up, metres; at yaw 0 the agent looks along -Z (Habitat's convention).
Symbols: V vertices, F faces.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SceneMesh:
    """A triangle mesh with per-corner colours and optional UV textures."""

    vertices: np.ndarray
    """(V, 3) float32 world positions, Y up, metres"""
    faces: np.ndarray
    """(F, 3) int32 vertex indices"""
    corner_colors: np.ndarray
    """(F, 3, 3) float32 RGB in [0, 1] at each face corner (material colour x vertex colour)"""
    face_texture: np.ndarray
    """(F,) int32 index into ``textures``, -1 for an untextured face"""
    face_uv: np.ndarray | None = None
    """(F, 3, 2) float32 UV per corner, trimesh's convention (v up, origin bottom-left, repeat wrap)"""
    textures: list[np.ndarray] = field(default_factory=list)
    """each (h, w, 3) uint8 RGB, row 0 at the top of the image"""
    id: str = ""
    """scene id: path relative to a scenes root, or the procedural spec"""
    up: str = "y"
    """the up axis of the source file ("y" or "z"); vertices are already Y-up"""
    content_hash: str = ""
    """SHA-256 of the source file, or of generator version + seed for procedural scenes"""
    source: str = ""
    """file path or procedural spec it came from (for error messages)"""

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        self.corner_colors = np.ascontiguousarray(self.corner_colors, dtype=np.float32)
        self.face_texture = np.ascontiguousarray(self.face_texture, dtype=np.int32)
        if self.face_uv is not None:
            self.face_uv = np.ascontiguousarray(self.face_uv, dtype=np.float32)
        F = len(self.faces)
        if self.corner_colors.shape != (F, 3, 3):
            raise ValueError(f"corner_colors must be (F, 3, 3), got {self.corner_colors.shape}")
        if self.face_texture.shape != (F,):
            raise ValueError(f"face_texture must be (F,), got {self.face_texture.shape}")

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner."""
        return np.stack([self.vertices.min(0), self.vertices.max(0)])

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) float32 corner positions."""
        return self.vertices[self.faces]

    @property
    def num_textured_faces(self) -> int:
        return int((self.face_texture >= 0).sum())
