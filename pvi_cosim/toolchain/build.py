"""Build the built-in pythonfmu FMUs from `fmus/`, with units added and a content-hash cache.

An FMU's folder under `fmus/` holds the slave script `<ModelName>.py` (class `<ModelName>`) and
any stdlib-only helper modules beside it; every `.py` file there is packed as a project file. The
slave class may carry `UNITS = {variable name: unit}`: pythonfmu 0.7 writes no units, so they are
added to modelDescription.xml here, with a matching <UnitDefinitions> block.

The linux64 binary is then patched for C hosts (`pvi_cosim.toolchain.shim`: pythonfmu's binary does not link
libpython, pythonfmu issue #202) when gcc, patchelf and a shared libpython are there; otherwise the
FMU is left as pythonfmu built it, fine for Python hosts, and a warning says why. See
docs/fmu-hosts.md.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.util
import os
import shutil
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from xml.etree import ElementTree as ET

import pythonfmu
from pythonfmu.builder import FmuBuilder

from pvi_cosim.core import resources
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.units import UNITS
from pvi_cosim.toolchain import lean, shim

FMU_SOURCES = resources.fmu_sources()

#: Built-in FMUs: model name -> source folder under `fmus/`.
BUILTIN: dict[str, str] = {
    "PviPlant": "pvi_plant",
    "TdcController": "tdc_controller",
    "PidController": "pid_controller",
    "LevellingController": "levelling_controller",
}

# Bump when the post-processing below changes, so cached FMUs are rebuilt.
_BUILD_RECIPE = "6"


def build_dir() -> Path:
    """Where built FMUs are cached (`pvi_cosim.core.resources.cache_root`)."""
    return resources.cache_root()


def source_files(name: str) -> list[Path]:
    """The files packed into built-in FMU `name`, slave script first."""
    if name not in BUILTIN:
        raise BadInput(f"unknown built-in FMU {name!r}; built-ins are {', '.join(sorted(BUILTIN))}")
    folder = FMU_SOURCES / BUILTIN[name]
    script = folder / f"{name}.py"
    if not script.is_file():
        raise BadInput(f"{script}: slave script of built-in FMU {name!r} is missing")
    helpers = sorted(p for p in folder.glob("*.py") if p != script)
    # Stdlib helpers shared by several FMUs (e.g. the controllers' sample clock) go into each.
    shared = sorted((FMU_SOURCES / "common").glob("*.py"))
    return [script, *helpers, *shared]


_HASHES: dict[tuple, str] = {}


def source_hash(name: str) -> str:
    """Hash of everything that determines the built FMU's content.

    Remembered per process while the sources' stat and the build environment stay the same: a
    sweep resolves every built-in FMU for each of its points, on the client and in each worker, and
    hashing the sources and asking sysconfig for the compiler's paths each time cost 17 ms per FMU.
    """
    files = source_files(name)
    stats = tuple((str(p), st.st_mtime_ns, st.st_size) for p in files for st in [p.stat()])
    env = tuple(os.environ.get(k) for k in ("CC", "PATH", lean.ENV))
    key = (name, stats, env)
    if key not in _HASHES:
        if len(_HASHES) > 256:
            _HASHES.clear()
        _HASHES[key] = _source_hash(name)
    return _HASHES[key]


def _source_hash(name: str) -> str:
    digest = hashlib.sha256()
    recipe = f"{_BUILD_RECIPE}:{pythonfmu.__version__}:{sys.version_info[:2]}:{shim.recipe()}:{lean.recipe()}"
    digest.update(recipe.encode())
    for path in source_files(name):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    # Parallel test workers and dask workers may build at once: one builds, the others wait.
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def build_fmu(name: str, out_dir: Path | None = None, *, force: bool = False) -> Path:
    """Build built-in FMU `name` into `out_dir` (default: the cache) unless an up-to-date one is there.

    Returns the path of `<out_dir>/<name>.fmu`.
    """
    files = source_files(name)
    return cached_build(name, source_hash(name), lambda target: build_script(files[0], target, files[1:]),
                        out_dir, force=force)


def cached_build(name: str, wanted: str, make: Callable[[Path], object], out_dir: Path | None = None, *,
                 force: bool = False) -> Path:
    """`<out_dir>/<name>.fmu`, made by `make(target)` unless its stamp already holds the hash `wanted`.

    The stamp is written after a successful build only, under a lock, so concurrent processes (a
    sweep's workers) build once and never see a half-written FMU.
    """
    out_dir = Path(out_dir) if out_dir is not None else build_dir()
    target = out_dir / f"{name}.fmu"
    stamp = out_dir / f"{name}.fmu.sha256"
    with _locked(out_dir / ".build.lock"):
        if not force and target.is_file() and stamp.is_file() and stamp.read_text().strip() == wanted:
            return target
        make(target)
        stamp.write_text(wanted + "\n")
    return target


def build_script(script: Path, target: Path, project_files: Sequence[Path] = ()) -> Path:
    """Build any pythonfmu slave script (class named as the file) into `target`, units added."""
    script = Path(script)
    with tempfile.TemporaryDirectory(prefix=f"pvi-build-{script.stem}-") as tmp:
        # pythonfmu imports the script from its own folder, so stage it beside its helpers.
        stage = Path(tmp) / "src"
        stage.mkdir()
        for f in [script, *project_files]:
            shutil.copy2(f, stage / Path(f).name)
        script = stage / script.name
        project_files = [stage / Path(f).name for f in project_files]
        built = FmuBuilder.build_FMU(script, dest=tmp, project_files=list(project_files),
                                     canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        units, feedthrough = _declared(script, script.stem)
        _rewrite_model_description(Path(built), units, feedthrough)
        _use_export_layer(Path(built))
        _add_c_host_support(Path(built))
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.parent / f".{target.name}.partial"
        shutil.copyfile(built, partial)
        os.replace(partial, target)
    return target


def build_all(out_dir: Path | None = None, *, force: bool = False) -> dict[str, Path]:
    """Build every built-in FMU; returns model name -> FMU path."""
    return {name: build_fmu(name, out_dir, force=force) for name in BUILTIN}


def builtin_path(name: str) -> Path:
    """Path of built-in FMU `name`, building it on first use."""
    return build_fmu(name)


_warned: set[str] = set()


def _warn_once(key: str, text: str) -> None:
    """A build-environment limitation, said once per process however many FMUs are built."""
    if key not in _warned:
        _warned.add(key)
        warnings.warn(text, RuntimeWarning, stacklevel=4)


def _use_export_layer(fmu: Path) -> bool:
    """Swap in the lean export layer unless $PVI_COSIM_EXPORT_LAYER=pythonfmu; warn once if it cannot be built."""
    if lean.layer() != "lean":
        return False
    reason = lean.unavailable_reason()
    if reason is None:
        return lean.apply(fmu)
    _warn_once("lean", f"FMUs keep pythonfmu's export layer (slower, same results): {reason}")
    return False


def _add_c_host_support(fmu: Path) -> bool:
    """Patch `fmu`'s linux64 binary for C hosts if possible here; warn once per process if not."""
    reason = shim.unavailable_reason()
    if reason is None:
        return shim.patch_fmu(fmu)
    _warn_once("c-host", f"FMUs are built without C-host support (they still run in Python hosts): {reason}")
    return False


def _declared(script: Path, class_name: str) -> tuple[dict[str, str], dict[str, list[str]] | None]:
    """The slave class's UNITS and FEEDTHROUGH ({output: inputs it reads directly}, None when absent)."""
    spec = importlib.util.spec_from_file_location(f"_pvi_build_{class_name}", script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(script.parent))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(script.parent))
    cls = getattr(module, class_name)
    units = dict(getattr(cls, "UNITS", {}))
    unknown = sorted({u for u in units.values() if u not in UNITS})
    if unknown:
        raise BadInput(f"{script}: UNITS uses units not in pvi_cosim.core.units: {', '.join(unknown)}")
    feedthrough = getattr(cls, "FEEDTHROUGH", None)
    return units, None if feedthrough is None else {k: list(v) for k, v in feedthrough.items()}


def _add_dependencies(root: ET.Element, feedthrough: dict[str, list[str]], where: str) -> None:
    """`dependencies` on every ModelStructure/Outputs entry: the inputs it reads in the same step.

    pythonfmu writes none, which means "depends on every input": OMSimulator then finds an algebraic
    loop in every closed loop and iterates it each step. Our slaves compute their outputs in doStep,
    so an output depends on no input directly (FEEDTHROUGH = {}); InitialUnknowns keep pythonfmu's
    default, since exitInitializationMode does read the inputs.
    """
    svs = list(root.iter("ScalarVariable"))
    index = {sv.get("name"): i for i, sv in enumerate(svs, start=1)}
    inputs = {sv.get("name") for sv in svs if sv.get("causality") == "input"}
    outputs = root.find("ModelStructure/Outputs")
    for unknown in outputs if outputs is not None else []:
        name = svs[int(unknown.get("index", "0")) - 1].get("name")
        reads = feedthrough.get(name, [])
        bad = [r for r in reads if r not in inputs]
        if bad:
            raise BadInput(f"{where}: FEEDTHROUGH: {name}: {', '.join(bad)} is not an input of the slave")
        unknown.set("dependencies", " ".join(str(index[r]) for r in reads))


def _rewrite_model_description(fmu: Path, units: dict[str, str], feedthrough: dict[str, list[str]] | None) -> None:
    """Rewrite modelDescription.xml inside `fmu` with unit attributes, UnitDefinitions and the outputs'
    dependencies (when the slave declares FEEDTHROUGH)."""
    with zipfile.ZipFile(fmu) as zin:
        entries = [(info, zin.read(info.filename)) for info in zin.infolist()]
    root = ET.fromstring(next(data for info, data in entries if info.filename == "modelDescription.xml"))
    if feedthrough is not None:
        _add_dependencies(root, feedthrough, str(fmu))
    used: list[str] = []
    for sv in root.iter("ScalarVariable"):
        unit = units.get(sv.get("name", ""))
        real = sv.find("Real")
        if unit is None or real is None:
            continue
        real.set("unit", unit)
        if unit not in used:
            used.append(unit)
    if used:
        defs = ET.Element("UnitDefinitions")
        for unit in used:
            u = ET.SubElement(defs, "Unit", name=unit)
            base = {k: str(v) for k, v in UNITS[unit].items() if v != 0}
            ET.SubElement(u, "BaseUnit", base)
        # The FMI 2.0 schema's sequence puts UnitDefinitions after CoSimulation, before LogCategories.
        later = ("TypeDefinitions", "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables")
        anchor = next(i for i, el in enumerate(root) if el.tag in later)
        root.insert(anchor, defs)
    ET.indent(root, space="\t")
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")
    partial = fmu.with_suffix(".rewrite")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in entries:
            zout.writestr(info, xml if info.filename == "modelDescription.xml" else data)
    os.replace(partial, fmu)
