"""Scene -> view: the first stages of the data flow, wired once for every command.

A `ScenePipeline` owns the per-process caches (object models, BVHs, height maps), so a worker that
makes many scenes pays for each object only once.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from pydantic import Field, field_validator

from biggrasp.config import Config
from biggrasp.errors import ConfigError
from biggrasp.objects.collision import collision_parts
from biggrasp.objects.model import ObjectModel
from biggrasp.objects.sets import ObjectSet, ObjectSetConfig
from biggrasp.registry import Registry
from biggrasp.render.camera import Camera, CameraConfig, overhead_camera
from biggrasp.render.noise import add_depth_noise
from biggrasp.render.raycast import MeshBank
from biggrasp.render.view import RenderedView, render_view
from biggrasp.scene.clutter import GENERATOR_NAME, ClutterConfig
from biggrasp.scene.document import SceneDocument
from biggrasp.scene.scenarios import scenario
from biggrasp.scene.scene import Scene, resolve_scene
from biggrasp.scene.settle import SettleConfig
from biggrasp.warp_runtime import check_device_name


class PipelineConfig(Config):
    """Everything that decides a scene and its view, besides the seed."""

    generator: str = Field(GENERATOR_NAME, description="registered scene generator")
    objects: ObjectSetConfig = Field(default_factory=ObjectSetConfig)
    clutter: ClutterConfig = Field(default_factory=ClutterConfig)
    camera: CameraConfig = Field(default_factory=CameraConfig)
    settle: SettleConfig = Field(default_factory=SettleConfig, description="physics that settles the dropped pile ('none' keeps the drop)")
    device: str = Field("cpu", description="Warp device for ray casting: 'cpu' or 'cuda[:N]'")

    @field_validator("device")
    @classmethod
    def _device_spelling(cls, device: str) -> str:
        try:
            return check_device_name(device)
        except ConfigError as err:
            raise ValueError(str(err)) from None

    @classmethod
    def for_scenario(cls, name: str, **changes) -> "PipelineConfig":
        """The config of a paper scenario (s1, s2, s3) with optional field overrides."""
        s = scenario(name)
        return cls.parse({"clutter": s.clutter.model_dump(), "camera": s.camera.model_dump(), **changes})


# Mesh collections made by others, used by name: `--objects household` (29 YCB objects) or `adversarial`
# (14 Dex-Net/EGAD objects). They are not shipped; MESH_ROOT_ENV names the folder that holds them.
NAMED_MESH_FOLDERS = ("household", "adversarial")
MESH_ROOT_ENV = "BIGGRASP_MESH_ROOT"


def checkout_mesh_root() -> Path:
    """``shared/meshes`` beside the source checkout this package was imported from (``<repo>/../shared/meshes``).

    The package directory is ``<repo>/core`` in a checkout (installed editable), so the path does not depend on
    the current directory; for a wheel installed into site-packages it names a folder that does not exist.
    """
    return Path(__file__).resolve().parent.parent.parent / "shared" / "meshes"


def mesh_root() -> Path | None:
    """The folder holding the named mesh collections: ``$BIGGRASP_MESH_ROOT`` if set, else `checkout_mesh_root`
    when it exists, else None. The current directory plays no part."""
    env = os.environ.get(MESH_ROOT_ENV)
    if env:
        return Path(env).expanduser()
    beside = checkout_mesh_root()
    return beside if beside.is_dir() else None


def objects_config(spec: str, **changes) -> ObjectSetConfig:
    """``builtin``, a named mesh collection (``household``, ``adversarial``) or a folder path -> object-set config."""
    if not spec.strip():
        raise ConfigError(f"--objects {spec!r}: expected 'builtin', {', '.join(repr(n) for n in NAMED_MESH_FOLDERS)} or an existing folder of meshes")
    if spec == "builtin":
        return ObjectSetConfig.parse({"kind": "builtin", **changes})
    if spec in NAMED_MESH_FOLDERS:
        root = mesh_root()
        if root is None or not (root / spec).is_dir():
            where = f"{MESH_ROOT_ENV}={root}" if os.environ.get(MESH_ROOT_ENV) else f"${MESH_ROOT_ENV} is not set and there is no {checkout_mesh_root()}"
            raise ConfigError(
                f"--objects {spec}: no {spec!r} mesh folder found ({where}); set {MESH_ROOT_ENV} to the folder that holds "
                f"{' and '.join(NAMED_MESH_FOLDERS)}, or pass the folder's path"
            )
        return ObjectSetConfig.parse({"kind": "folder", "path": str((root / spec).resolve()), **changes})
    path = Path(spec).expanduser()
    if not path.is_dir():
        raise ConfigError(f"--objects {spec!r}: expected 'builtin', {', '.join(repr(n) for n in NAMED_MESH_FOLDERS)} or an existing folder of meshes")
    return ObjectSetConfig.parse({"kind": "folder", "path": str(path.resolve()), **changes})


class ScenePipeline:
    """Generates scenes from seeds (drop, then settle) and renders them.

    `stage_seconds` adds up the wall time of the ``drop`` and ``settle`` stages of every `scene` call, and
    `stage_cpu_seconds` this process's CPU time in them (on a shared machine wall time also counts the
    waits for a core; CPU time is the work).
    """

    def __init__(self, config: PipelineConfig, registry: Registry) -> None:
        self.config = config
        self.registry = registry
        self.bank = MeshBank(config.device)
        definition = registry.scene_generator(config.generator)
        clutter = definition.config_model.parse(config.clutter.model_dump())
        self.generator = definition.create(clutter, self.bank)
        self.object_set: ObjectSet = registry.object_set(config.objects.kind).factory(config.objects)
        self.stage_seconds = {"drop": 0.0, "settle": 0.0}
        self.stage_cpu_seconds = {"drop": 0.0, "settle": 0.0}
        self._parts: dict[str, tuple] = {}
        self._inertia: dict[str, tuple] = {}

    def camera(self, table_size_m: float | None = None) -> Camera:
        return overhead_camera(self.config.camera, table_size_m or self.config.clutter.table_size_m)

    def scene(self, seed: int) -> Scene:
        """The scene of `seed`: dropped by the generator, then settled unless ``settle.engine`` is 'none'."""
        t0, c0 = time.perf_counter(), time.process_time()
        document = self.generator.generate(self.object_set, seed).model_copy(update={"camera": self.config.camera})
        scene = Scene(document=document, models=tuple(self.object_set.load(o.source, o.scale) for o in document.objects))
        t1, c1 = time.perf_counter(), time.process_time()
        self.stage_seconds["drop"] += t1 - t0
        self.stage_cpu_seconds["drop"] += c1 - c0
        if self.config.settle.engine == "none":
            return scene
        from biggrasp.scene.settle import settle_scene

        scene = settle_scene(scene, self.config.settle, self.collision_parts, self.body_inertia)
        self.stage_seconds["settle"] += time.perf_counter() - t1
        self.stage_cpu_seconds["settle"] += time.process_time() - c1
        return scene

    def collision_parts(self, model: ObjectModel) -> tuple:
        """The convex pieces `model` is simulated with (see `objects.collision.collision_parts`), memoised."""
        parts = self._parts.get(model.key)
        if parts is None:
            parts = collision_parts(self.object_set, model, self.config.settle.decomposition)
            self._parts[model.key] = parts
        return parts

    def body_inertia(self, model: ObjectModel) -> tuple:
        """`scene.settle.principal_inertia` of `model` (principal moments, axes), memoised."""
        inertia = self._inertia.get(model.key)
        if inertia is None:
            from biggrasp.scene.settle import principal_inertia

            inertia = self._inertia[model.key] = principal_inertia(model)
        return inertia

    def resolve(self, document: SceneDocument) -> Scene:
        return resolve_scene(document, self.registry, self.object_set if document.object_set.get("kind") == self.object_set.kind else None)

    def render(self, scene: Scene) -> RenderedView:
        return render_view(scene.geometry(self.bank), self.camera(scene.table_size_m))

    def noisy_depth(self, view: RenderedView, seed: int):
        """Network input: the clean depth plus the configured Gaussian noise, seeded."""
        return add_depth_noise(view.depth, self.config.camera.depth_noise_sigma_m, seed)
