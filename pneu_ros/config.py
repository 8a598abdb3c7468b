"""Configuration files in ``config/`` and their typed views.

Every threshold of the paper lives in ``config/design.yaml`` with the paper's value as the
default. Each stage owns a frozen dataclass of its parameters (for example
``pneu_ros.fem.FemParams``) whose field defaults equal the file's (a test per section checks
that they agree) and whose ``__post_init__`` checks the ranges. This module finds, reads and
overrides the YAML, and builds those dataclasses strictly, always through
:func:`build_params`: an unknown key or a value of the wrong type is an
:class:`~pneu_ros.errors.InputError` naming the key. :func:`design_config` builds the whole
design file into one tree, :class:`DesignConfig`.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import yaml

from .errors import InputError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

    from .design.chambers import ChamberParams
    from .design.frame import FrameParams
    from .fabricate.pipeline import FabricateParams
    from .fem.params import FemParams
    from .mesh.remesh import WorkingSurfaceParams
    from .optimize.params import OptimizeParams

T = TypeVar("T", bound="DataclassInstance")

_PACKAGE_ROOT = Path(__file__).resolve().parent

# Bounds on every YAML and JSON input a user or a topic hands us: a config file, a sequence, a
# ~/script message. A "billion laughs" document (nested aliases) or a deeply nested one is
# refused instead of expanding into memory or overflowing the parser's recursion.
MAX_INPUT_BYTES = 4 * 2**20
MAX_NESTING = 64
MAX_ALIASES = 64
# Bound on a mesh file (surface or tet mesh), checked before it is read: 256 MiB holds a
# 3-million-vertex OBJ scan, some 200 times the paper's largest input.
MAX_MESH_BYTES = 256 * 2**20


class _BoundedLoader(yaml.SafeLoader):
    """A safe loader that counts alias uses and nesting depth while composing."""

    def __init__(self, stream: str, source: str) -> None:
        super().__init__(stream)
        self._source = source
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise InputError(f"{self._source}: more than {MAX_ALIASES} YAML aliases (refused: it could "
                                 "expand without bound)")
        self._depth += 1
        try:
            if self._depth > MAX_NESTING:
                raise InputError(f"{self._source}: nested deeper than {MAX_NESTING} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _nesting_depth(value: Any) -> int:
    """Depth of nested lists and mappings, iteratively (no recursion to overflow)."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, (list, dict)):
            deepest = max(deepest, depth)
            if depth <= MAX_NESTING:
                stack.extend((child, depth + 1) for child in (item.values() if isinstance(item, dict) else item))
    return deepest


def parse_bounded(text: str, source: str, json_first: bool = False) -> Any:
    """YAML (or, with ``json_first``, JSON then YAML) of at most :data:`MAX_INPUT_BYTES`, nested at most
    :data:`MAX_NESTING` deep, with at most :data:`MAX_ALIASES` aliases; anything else is an InputError."""
    import json

    if len(text.encode("utf-8", "surrogatepass")) > MAX_INPUT_BYTES:
        raise InputError(f"{source}: larger than {MAX_INPUT_BYTES // 2**20} MiB")
    if json_first:
        try:
            data = json.loads(text)
        except RecursionError:
            raise InputError(f"{source}: nested deeper than {MAX_NESTING} levels") from None
        except ValueError:
            pass
        else:
            if _nesting_depth(data) > MAX_NESTING:
                raise InputError(f"{source}: nested deeper than {MAX_NESTING} levels")
            return data
    loader = _BoundedLoader(text, source)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        kind = "neither JSON nor YAML" if json_first else "not valid YAML"
        raise InputError(f"{source}: {kind} ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise InputError(f"{source}: nested deeper than {MAX_NESTING} levels") from None
    finally:
        loader.dispose()


def read_text_bounded(path: str | os.PathLike[str]) -> str:
    """A UTF-8 text file of at most :data:`MAX_INPUT_BYTES`; anything else is an InputError naming it."""
    p = Path(path)
    try:
        with open(p, "rb") as handle:
            raw = handle.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror})") from None
    if len(raw) > MAX_INPUT_BYTES:
        raise InputError(f"{p}: larger than {MAX_INPUT_BYTES // 2**20} MiB")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: not UTF-8 text (byte {exc.start})") from None


def shipped_dir(name: str, environment_variable: str) -> Path:
    """A directory the package ships beside its code: ``config`` or ``firmware``.

    ``$environment_variable`` wins; then the source checkout's ``name/`` (a checkout has
    setup.py beside the package); then ``share/pneu_ros/name`` under each ament prefix
    (a colcon install), the venv or interpreter prefix (``pip install .``), and the folder
    holding the package (``pip install --target``).
    """
    env = os.environ.get(environment_variable)
    if env:
        return Path(env)
    checkout = _PACKAGE_ROOT.parent
    candidates = [checkout / name] if (checkout / "setup.py").is_file() else []
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [os.environ.get("VIRTUAL_ENV", "") or sys.prefix, str(checkout)]
    candidates += [Path(prefix) / "share" / "pneu_ros" / name for prefix in prefixes]
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise InputError(f"{name} directory not found; looked in {', '.join(map(str, candidates))} "
                     f"(set {environment_variable} to choose one)")


def config_dir() -> Path:
    """The directory holding the shipped configuration files (``$PNEU_CONFIG_DIR`` wins)."""
    return shipped_dir("config", "PNEU_CONFIG_DIR")


def config_path(name: str) -> Path:
    """Path of a shipped configuration file such as ``design.yaml``."""
    return config_dir() / name


def load_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a YAML mapping; a missing, unreadable or non-mapping file is an InputError."""
    p = Path(path)
    data = parse_bounded(read_text_bounded(p), str(p))
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputError(f"{p}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` overrides (``--set``); values are parsed by :func:`parse_scalar`."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise InputError(f"--set {item!r}: expected key=value, for example frame.edge_length=6e-3")
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            child = node.get(part)
            if not isinstance(child, dict):
                raise InputError(f"--set {item!r}: {part!r} is not a section of the configuration")
            node[part] = dict(child)
            node = node[part]
        if parts[-1] not in node:
            raise InputError(f"--set {item!r}: unknown key {key!r}")
        value, current = parse_scalar(raw), node[parts[-1]]
        if isinstance(current, bool) and not isinstance(value, bool):
            raise InputError(f"--set {item!r}: {key} is true or false, got {raw!r}")
        if isinstance(current, (int, float)) and not isinstance(current, bool) and value != SUPPLY and \
                (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise InputError(f"--set {item!r}: {key} is a number, got {raw!r}")
        node[parts[-1]] = value
    return out


def parse_scalar(raw: str) -> Any:
    """A command-line value: int, then float (``8e-3``, which YAML 1.1 reads as a string), then YAML."""
    for convert in (int, float):
        try:
            return convert(raw)
        except ValueError:
            pass
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        return raw


# ``optimize.max_pressure: supply`` in design.yaml: bound every designed pressure by the rig's
# supply, the one number in config/calibration.yaml that the valve driver and the simulated rig use.
SUPPLY = "supply"


def supply_pressure(path: str | os.PathLike[str] | None = None) -> float:
    """The rig's regulated supply, Pa gauge: ``calibration.supply_pressure`` of calibration.yaml
    (default: the shipped one)."""
    p = Path(path) if path is not None else config_path("calibration.yaml")
    section = load_yaml(p).get("calibration")
    value = section.get("supply_pressure") if isinstance(section, dict) else None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise InputError(f"{p}: calibration.supply_pressure must be a number > 0 (Pa gauge), got {value!r}")
    return float(value)


def load_design_config(path: str | os.PathLike[str] | None = None,
                       overrides: Sequence[str] = ()) -> dict[str, Any]:
    """The design configuration as a plain mapping of sections, with overrides applied.

    ``optimize.max_pressure: supply`` (the default) becomes the rig's supply pressure
    (:func:`supply_pressure`), so that a design asks for nothing the rig cannot give.
    """
    p = Path(path) if path is not None else config_path("design.yaml")
    data = load_yaml(p)
    if not data:  # an empty file would silently mean every default: more likely a mistake
        raise InputError(f"{p}: holds no configuration sections (see config/design.yaml)")
    data = apply_overrides(data, overrides)
    optimize = data.get("optimize")
    if isinstance(optimize, dict) and optimize.get("max_pressure") == SUPPLY:
        optimize["max_pressure"] = supply_pressure()
    return data


def build_params(cls: type[T], values: Mapping[str, Any] | None, section: str) -> T:
    """Build the frozen dataclass ``cls`` from ``values``, strictly.

    Unknown keys are refused, and numbers are checked against the field's default type so
    that ``"6mm"`` for a float fails with the key's name.
    """
    values = dict(values or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise InputError(f"config section {section!r}: unknown key(s) {', '.join(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        default = fields[name].default
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if ok and isinstance(default, float):
                value = float(value)
        elif isinstance(default, str):
            ok = isinstance(value, str)
        else:
            ok = True
        if not ok:
            raise InputError(f"config key {section}.{name}: expected {type(default).__name__}, got {value!r}")
        kwargs[name] = value
    return cls(**kwargs)


def check_ranges(params: object, section: str, *, positive: Sequence[str] = (),
                 at_least_one: Sequence[str] = (), non_negative: Sequence[str] = ()) -> None:
    """Refuse a params dataclass whose named fields are out of range, naming ``section.field``.

    ``positive``: must be > 0 (NaN fails); ``at_least_one``: counts >= 1; ``non_negative``: >= 0.
    Every named field must be finite as well (no parameter means anything at infinity).

    Raises:
        InputError: for the first field out of range.
    """
    import math

    for names, ok, rule in ((positive, lambda v: v > 0, "> 0"), (at_least_one, lambda v: v >= 1, ">= 1"),
                            (non_negative, lambda v: v >= 0, ">= 0")):
        for name in names:
            value = getattr(params, name)
            if not ok(value):
                raise InputError(f"{section}.{name}: must be {rule}, got {value}")
            if not math.isfinite(value):
                raise InputError(f"{section}.{name}: must be finite, got {value}")


@dataclasses.dataclass(frozen=True)
class DesignConfig:
    """``config/design.yaml`` as one typed, validated tree: a frozen dataclass per section."""

    fem: FemParams
    surface: WorkingSurfaceParams
    chambers: ChamberParams
    frame: FrameParams
    optimize: OptimizeParams
    fabricate: FabricateParams


def design_config(config: Mapping[str, Any] | None = None) -> DesignConfig:
    """Build every section of a design configuration (default: :func:`load_design_config`).

    A section left out takes its dataclass's defaults. Call it before any work, so that an
    unknown section or key, a wrong type or a value out of range is refused at once.

    Raises:
        InputError: naming ``section.key`` (or the unknown section).
    """
    from .design.chambers import ChamberParams
    from .design.frame import FrameParams
    from .fabricate.pipeline import FabricateParams
    from .fem.params import FemParams
    from .mesh.remesh import WorkingSurfaceParams
    from .optimize.params import OptimizeParams

    config = load_design_config() if config is None else config
    sections = {"fem": FemParams, "surface": WorkingSurfaceParams, "chambers": ChamberParams, "frame": FrameParams,
                "optimize": OptimizeParams, "fabricate": FabricateParams}
    unknown = sorted(set(config) - set(sections))
    if unknown:
        raise InputError(f"design configuration: unknown section(s) {', '.join(unknown)}; "
                         f"known: {', '.join(sections)}")
    built: dict[str, Any] = {name: build_params(cls, config.get(name), name) for name, cls in sections.items()}
    return DesignConfig(**built)
