"""Object sets: where scene objects come from (procedural built-ins or a folder of mesh files)."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
import trimesh
from pydantic import Field, field_validator, model_validator

from biggrasp.config import Config
from biggrasp.errors import ConfigError, MeshError
from biggrasp.files import file_sha256
from biggrasp.objects.mesh_io import MESH_SUFFIXES, load_mesh
from biggrasp.objects.model import ObjectModel, ObjectSource
from biggrasp.objects.stable_poses import default_cache_dir, stable_poses


class ObjectSetConfig(Config):
    """Which objects a scene draws from, and how they are scaled and weighed."""

    kind: str = Field("builtin", description="registered object-set kind: 'builtin' (procedural) or 'folder'")
    path: Path | None = Field(None, description="folder of OBJ/STL/PLY meshes in metres (kind 'folder')")
    names: tuple[str, ...] | None = Field(None, description="use only these objects (recipe names or file stems)")
    # Paper section IV-A3: meshes rescaled by 0.5, 0.75 and 1.0.
    scales: tuple[float, ...] = Field((0.5, 0.75, 1.0), min_length=1, description="uniform scale factors")
    # Uniform density; 500 kg/m^3 sits between packaged food (~400) and solid plastic (~1000).
    density_kg_m3: float = Field(500.0, gt=1.0, le=25000.0, description="uniform density, kg/m^3")
    cache_dir: Path | None = Field(None, description="cache of stable poses and drop footprints; default $BIGGRASP_CACHE_DIR or ~/.cache/biggrasp")

    @field_validator("scales")
    @classmethod
    def _positive_scales(cls, scales: tuple[float, ...]) -> tuple[float, ...]:
        for s in scales:
            if not 0.05 <= s <= 10.0:
                raise ValueError(f"every scale must be in [0.05, 10], got {s}")
        return scales

    @model_validator(mode="after")
    def _folder_needs_path(self) -> "ObjectSetConfig":
        if self.kind == "folder" and self.path is None:
            raise ValueError("kind 'folder' needs a path")
        return self


class ObjectSet:
    """Base of every object set: turns a source into an `ObjectModel` at a scale, memoised.

    Subclasses set `kind`, list their `keys()`, give the `source()` of a key and `_build()` the
    unscaled mesh (and convex parts, if any) of a source.
    """

    kind: ClassVar[str]

    def __init__(self, config: ObjectSetConfig) -> None:
        self.config = config
        self.cache_dir = config.cache_dir if config.cache_dir is not None else default_cache_dir()
        self._unscaled: dict[str, tuple[str, trimesh.Trimesh, tuple[trimesh.Trimesh, ...]]] = {}
        self._models: dict[tuple[str, float], ObjectModel] = {}

    def keys(self) -> tuple[str, ...]:
        raise NotImplementedError

    def source(self, key: str) -> ObjectSource:
        raise NotImplementedError

    def _build(self, source: ObjectSource) -> tuple[str, trimesh.Trimesh, tuple[trimesh.Trimesh, ...]]:
        raise NotImplementedError

    def load(self, source: ObjectSource, scale: float) -> ObjectModel:
        """The object of `source` scaled by `scale`, with mass properties and stable poses."""
        if source.object_set != self.kind:
            raise ConfigError(f"object set {self.kind!r} cannot load an object of set {source.object_set!r}")
        if not scale > 0:
            raise ConfigError(f"object scale must be > 0, got {scale}")
        ident = source.model_dump_json()
        memo = self._models.get((ident, scale))
        if memo is not None:
            return memo
        if ident not in self._unscaled:
            self._unscaled[ident] = self._build(source)
        name, mesh1, parts1 = self._unscaled[ident]
        mesh1.density = self.config.density_kg_m3
        com1 = np.asarray(mesh1.center_mass, dtype=np.float64)
        poses, probs = stable_poses(mesh1, com1, scale, self.cache_dir)
        mesh = mesh1.copy()
        mesh.apply_scale(scale)
        mesh.density = self.config.density_kg_m3
        parts = tuple(p.copy().apply_scale(scale) for p in parts1)
        model = ObjectModel(
            name=name,
            source=source,
            scale=float(scale),
            mesh=mesh,
            density_kg_m3=self.config.density_kg_m3,
            mass_kg=float(mesh.mass),
            centre_of_mass=com1 * scale,
            stable_poses=poses,
            stable_probabilities=probs,
            convex_parts=parts,
        )
        self._models[(ident, scale)] = model
        return model

    def model(self, key: str, scale: float) -> ObjectModel:
        return self.load(self.source(key), scale)


class BuiltinObjectSet(ObjectSet):
    """The embedded procedural household set (see `biggrasp.objects.shapes`); needs no download."""

    kind = "builtin"

    def keys(self) -> tuple[str, ...]:
        from biggrasp.objects.shapes import BUILTIN_SHAPES

        names = tuple(BUILTIN_SHAPES)
        if self.config.names is None:
            return names
        unknown = [n for n in self.config.names if n not in BUILTIN_SHAPES]
        if unknown:
            raise ConfigError(f"unknown built-in objects {unknown}; available: {', '.join(names)}")
        return tuple(self.config.names)

    def source(self, key: str) -> ObjectSource:
        from biggrasp.objects.shapes import BUILTIN_SHAPES

        if key not in BUILTIN_SHAPES:
            raise ConfigError(f"unknown built-in object {key!r}; available: {', '.join(BUILTIN_SHAPES)}")
        return ObjectSource(object_set=self.kind, key=key)

    def _build(self, source: ObjectSource) -> tuple[str, trimesh.Trimesh, tuple[trimesh.Trimesh, ...]]:
        from biggrasp.objects.shapes import build_shape

        try:
            built = build_shape(source.key, **source.params)
        except ValueError as err:
            raise ConfigError(f"built-in object {source.key!r}: {err}") from None
        return source.key, built.mesh, tuple(built.parts)


class MeshFolderObjectSet(ObjectSet):
    """Every OBJ/STL/PLY file in a folder (not recursive), in metres."""

    kind = "folder"

    def __init__(self, config: ObjectSetConfig) -> None:
        super().__init__(config)
        folder = Path(config.path).expanduser()
        if not folder.is_dir():
            raise ConfigError(f"object folder {folder} does not exist or is not a directory")
        self.folder = folder.resolve()
        named = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
        dangling = [p for p in named if p.is_symlink() and not p.exists()]
        if dangling:  # else the set would silently lack that object
            raise MeshError(f"{dangling[0]}: a link to {dangling[0].readlink()}, which does not exist"
                            + (f" (and {len(dangling) - 1} more such links in {folder})" if len(dangling) > 1 else ""))
        files = [p for p in named if p.is_file()]
        if not files:
            raise ConfigError(f"object folder {folder} holds no {'/'.join(MESH_SUFFIXES)} files")
        self._files = {p.stem: p for p in files}
        stems = [p.stem for p in files]
        # Files sharing a name (cup.stl, cup.obj) are refused once that name is drawn; a scene's own
        # files are loaded by path, so a clash elsewhere in the folder does not stop them.
        self._clashes = {stem: sorted(p.name for p in files if p.stem == stem) for stem in stems if stems.count(stem) > 1}

    def _refuse_clashes(self, names) -> None:
        clashing = [f for n in names if n in self._clashes for f in self._clashes[n]]
        if clashing:
            raise ConfigError(f"object folder {self.folder}: mesh files {clashing} share a name; object names must be unique")

    def keys(self) -> tuple[str, ...]:
        if self.config.names is None:
            self._refuse_clashes(self._files)
            return tuple(self._files)
        unknown = [n for n in self.config.names if n not in self._files]
        if unknown:
            raise ConfigError(f"no mesh files named {unknown} in {self.folder}")
        self._refuse_clashes(self.config.names)
        return tuple(self.config.names)

    def source(self, key: str) -> ObjectSource:
        if key not in self._files:
            raise ConfigError(f"no mesh file named {key!r} in {self.folder}")
        self._refuse_clashes([key])
        path = self._files[key]
        return ObjectSource(object_set=self.kind, key=str(path), sha256=file_sha256(path))

    def _build(self, source: ObjectSource) -> tuple[str, trimesh.Trimesh, tuple[trimesh.Trimesh, ...]]:
        path = Path(source.key)
        if not path.is_file():
            raise MeshError(f"{path}: mesh file of this scene no longer exists")
        if source.sha256 is not None and file_sha256(path) != source.sha256:
            raise MeshError(f"{path}: file changed since the scene was made (sha256 differs)")
        return path.stem, load_mesh(path), ()
