"""fitmat from Python: ctypes over the C API of libfitmat (fitmat/fitmat.h).

    import fitmat
    ds = fitmat.Dataset("out/kapton")
    g = ds.grids(16)                 # {"power", "theta_deg", "hits", "missing_fraction"}: [steps, N, N]
    material, report = fitmat.fit(ds, grid=16)
    power, digits = material.evaluate(u, v, theta_deg, range_m)
    findings = fitmat.diagnose(ds)
    outcomes = fitmat.batch(["scans/a", "scans/b"], "library")   # Dask (fitmat.cluster)

Handles are owned by their objects: use them as context managers, call close(), or let
the garbage collector release them. Errors raise fitmat.Error with the library's message.
"""
import ctypes
import enum
import json
import os
import weakref

import numpy as np

from . import _lib
from ._lib import lib
from .results import Base, Diagnosis, Finding, FitReport, Metrics, Unexplained

__all__ = ["Base", "Diagnosis", "Finding", "FitReport", "Metrics", "Unexplained", "Status", "Error", "InvalidArgumentError", "BadInputError", "IOFailure", "LimitError", "DeviceError", "OutOfMemory",
           "InternalError", "Cancelled", "Context", "Dataset", "Material", "BaseProblem", "fit", "simulate", "compare", "diagnose", "effects", "batch",
           "version"]


class Status(enum.IntEnum):
    """fm_status of fitmat/fitmat.h: the pinned codes."""
    OK = 0
    INVALID_ARGUMENT = -1
    BAD_INPUT = -2
    IO = -3
    LIMIT = -4
    DEVICE = -5
    OUT_OF_MEMORY = -6
    INTERNAL = -7
    CANCELLED = -8


class Error(RuntimeError):
    """A fitmat call failed: `status` is its Status, the message names what. Each status has
    its own subclass, so that callers can catch, say, BadInputError alone."""
    status = None

    def __init__(self, status, message):
        super().__init__(message)
        self.status = Status(status) if status in Status._value2member_map_ else status


class InvalidArgumentError(Error, ValueError):
    """NULL where a value is needed, a wrong size, a closed handle."""


class BadInputError(Error):
    """A file or an in-memory scan the library cannot accept."""


class IOFailure(Error, OSError):
    """Reading or writing failed."""


class LimitError(Error):
    """A documented cap was passed (docs/limits.md)."""


class DeviceError(Error):
    """No usable Vulkan device, or the device failed."""


class OutOfMemory(Error, MemoryError):
    pass


class InternalError(Error):
    """A bug: please report it with its message."""


class Cancelled(Error):
    """The progress callback asked the call to stop; it wrote nothing."""


_ERRORS = {Status.INVALID_ARGUMENT: InvalidArgumentError, Status.BAD_INPUT: BadInputError, Status.IO: IOFailure,
           Status.LIMIT: LimitError, Status.DEVICE: DeviceError, Status.OUT_OF_MEMORY: OutOfMemory,
           Status.INTERNAL: InternalError, Status.CANCELLED: Cancelled}


def _error(status, message):
    """The Error subclass for `status` (Error itself for a code this package does not know)."""
    return _ERRORS.get(status, Error)(status, message)


def _check(status, context=None):
    """Raises for a failed call; first what a callback of `context` raised during it."""
    pending = getattr(context, "_pending", None)
    if pending is not None:
        context._pending = None
        raise pending
    if status != 0:
        raise _error(status, lib.fm_last_error().decode("utf-8", "replace") or f"fitmat error {status}")


def _take_string(ptr):
    try:
        return ctypes.string_at(ptr.value).decode("utf-8") if ptr.value else ""
    finally:
        lib.fm_free(ptr)


def version():
    """The library's version, "MAJOR.MINOR.PATCH"."""
    return lib.fm_version_string().decode()


def _path(p):
    return os.fsencode(os.fspath(p))


class _Handle:
    _destroy = None

    def _own(self, ptr):
        self._ptr = ptr
        self._finalizer = weakref.finalize(self, type(self)._destroy, ptr)

    @classmethod
    def _adopt(cls, ptr, **attributes):
        """An object around a handle the library made (no public constructor takes one)."""
        obj = cls.__new__(cls)
        obj.__dict__.update(attributes)
        obj._own(ptr)
        return obj

    @property
    def handle(self):
        if not self._finalizer.alive:
            raise ValueError(f"{type(self).__name__} is closed")
        return self._ptr

    def close(self):
        """Releases the handle now; later use raises ValueError."""
        self._finalizer()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Context(_Handle):
    """The compute device: backend "auto", "cpu" or "vulkan" (device_index for vulkan)."""

    _destroy = staticmethod(lib.fm_context_destroy)

    def __init__(self, backend="auto", device_index=-1, log=None, progress=None):
        """`log(level, message)`: 0 progress, 1 info, 2 warning. `progress(stage, fraction)`
        is called as fit, diagnose and batch fits go on; returning False stops the call,
        which then raises Error with status -8 (cancelled) and writes nothing. An exception
        raised in it stops the call too, and the call raises that exception."""
        backends = {"auto": 0, "cpu": 1, "vulkan": 2}
        if backend not in backends:
            raise ValueError(f"backend must be one of {sorted(backends)}")
        self._log = _lib.LOG_FN(lambda user, level, msg: log(level, msg.decode())) if log else _lib.LOG_FN()

        self._pending = None

        def relay(user, stage, fraction):
            try:
                return 0 if progress(stage.decode(), fraction) is not False else 1
            except BaseException as e:  # it may not cross into C: it stops the call, which raises it
                self._pending = self._pending or e
                return 1

        self._progress = _lib.PROGRESS_FN(relay) if progress else _lib.PROGRESS_FN()
        opts = _lib.ContextOptions(struct_size=ctypes.sizeof(_lib.ContextOptions), backend=backends[backend], device_index=device_index,
                                   log=self._log, progress=self._progress)
        ptr = ctypes.c_void_p()
        _check(lib.fm_context_create(ctypes.byref(ptr), ctypes.byref(opts)))
        self._own(ptr)

    @property
    def device(self):
        """(backend, device in words)."""
        b, d = ctypes.c_char_p(), ctypes.c_char_p()
        _check(lib.fm_context_device(ctypes.byref(b), ctypes.byref(d), self.handle))
        return b.value.decode(), d.value.decode()


class Dataset(_Handle):
    """A fitmat-scan/1 dataset, from a folder or (from_memory) from arrays."""

    _destroy = staticmethod(lib.fm_scan_destroy)

    def __init__(self, path, context=None):
        self.context = context or Context("cpu")
        ptr = ctypes.c_void_p()
        _check(lib.fm_scan_open(ctypes.byref(ptr), self.context.handle, _path(path)))
        self._own(ptr)

    @classmethod
    def from_memory(cls, experiment, clouds, context=None):
        """`experiment`: experiment.json's text or a dict; `clouds`: per step an array
        [n, 4] of x, y, z (m, sensor frame) and digits."""
        context = context or Context("cpu")
        text = experiment if isinstance(experiment, str) else json.dumps(experiment)
        arrays = [np.ascontiguousarray(c, dtype=np.float32).reshape(-1, 4) for c in clouds]
        steps = (_lib.StepPoints * max(1, len(arrays)))()
        for i, a in enumerate(arrays):
            steps[i] = _lib.StepPoints(xyzd=a.ctypes.data_as(ctypes.POINTER(ctypes.c_float)), count=a.shape[0])
        ptr = ctypes.c_void_p()
        _check(lib.fm_scan_from_memory(ctypes.byref(ptr), context.handle, text.encode(), steps, len(arrays)))
        return cls._adopt(ptr, context=context)

    @property
    def steps(self):
        n = ctypes.c_size_t()
        _check(lib.fm_scan_steps(ctypes.byref(n), self.handle))
        return n.value

    @property
    def material(self):
        """The sample's name (experiment.json's "material")."""
        name = ctypes.c_char_p()
        _check(lib.fm_scan_material(ctypes.byref(name), self.handle))
        return name.value.decode()

    def grids(self, n=16):
        """Intensity grids (eqs. 2-3) keyed as the CLI's JSON: power (W), theta_deg,
        hits, missing_fraction, each [steps, n, n] with NaN for no value; angle_deg per
        step; step_limit."""
        steps = self.steps
        out = {k: np.empty((steps, n, n)) for k in ("power", "theta_deg", "missing_fraction")}
        out["hits"] = np.empty((steps, n, n), dtype=np.int32)
        out["angle_deg"] = np.empty(steps)
        g = _lib.Grids(steps=steps, n=n)
        dbl = ctypes.POINTER(ctypes.c_double)
        g.power, g.theta_deg, g.missing_fraction, g.angle_deg = (out[k].ctypes.data_as(dbl) for k in ("power", "theta_deg", "missing_fraction", "angle_deg"))
        g.hits = out["hits"].ctypes.data_as(ctypes.POINTER(ctypes.c_int32))
        _check(lib.fm_scan_grids(ctypes.byref(g), self.handle, n, 0))
        out["step_limit"] = g.step_limit
        return out


class Material(_Handle):
    """A fitted material: a base BSDF times per-cell, per-degree measured factors."""

    _destroy = staticmethod(lib.fm_material_destroy)

    def __init__(self, *args, **kwargs):
        raise TypeError("a Material comes from Material.load(folder) or fitmat.fit()")

    @classmethod
    def load(cls, folder):
        ptr = ctypes.c_void_p()
        _check(lib.fm_material_load(ctypes.byref(ptr), _path(folder)))
        return cls._adopt(ptr)

    def save(self, folder):
        _check(lib.fm_material_save(self.handle, _path(folder)))

    def mdl(self):
        """The MDL module's source."""
        p = ctypes.c_void_p()
        _check(lib.fm_material_mdl(ctypes.byref(p), self.handle))
        return _take_string(p)

    @property
    def grid(self):
        n = ctypes.c_int()
        _check(lib.fm_material_grid(ctypes.byref(n), self.handle))
        return n.value

    @property
    def name(self):
        """The material's MDL name."""
        n = ctypes.c_char_p()
        _check(lib.fm_material_name(ctypes.byref(n), self.handle))
        return n.value.decode()

    def evaluate(self, u, v, theta_deg, range_m, context=None):
        """Expected power (W) and reading (digits) for hits at texture coordinates u, v
        (0..1), incidence angles (deg) and ranges (m); arrays broadcast to one shape."""
        if context is None:
            # The material's own cpu context, made once: a simulator calls this every frame.
            if getattr(self, "_context", None) is None:
                self._context = Context("cpu")
            context = self._context
        arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float32) for a in (u, v, theta_deg, range_m)))
        shape = arrays[0].shape
        flat = [np.ascontiguousarray(a).ravel() for a in arrays]
        power, digits = np.empty(flat[0].size, np.float32), np.empty(flat[0].size, np.float32)
        fp = ctypes.POINTER(ctypes.c_float)
        _check(lib.fm_material_evaluate(power.ctypes.data_as(fp), digits.ctypes.data_as(fp), context.handle, self.handle,
                                        *(a.ctypes.data_as(fp) for a in flat), flat[0].size))
        return power.reshape(shape), digits.reshape(shape)


ENCODINGS = {"float": 0, "u8": 1, "u16": 2}


def fit_options(grid=16, encoding="float", optimizer="neldermead", folds=5, smoothing_deg=0.0, correct=False,
                glossy="simple_glossy", diffuse_model="fujii", base="physical"):
    """fm_fit_options filled by keyword and checked: what fit() and fitmat.batch() pass."""
    if base not in ("physical", "single"):
        raise ValueError("base must be physical or single")
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {sorted(ENCODINGS)}")
    if diffuse_model not in ("fujii", "classic"):
        raise ValueError("diffuse_model must be fujii or classic")
    return _lib.FitOptions(struct_size=ctypes.sizeof(_lib.FitOptions), grid=grid, encoding=ENCODINGS[encoding],
                           optimizer=optimizer.encode(), folds=folds, smoothing_deg=smoothing_deg, correct=1 if correct else 0,
                           glossy=glossy.encode(), classic_diffuse=1 if diffuse_model == "classic" else 0,
                           single_base=1 if base == "single" else 0)


class BaseProblem(_Handle):
    """The paper's choice of base parameters (section 4.3) as a function: the reward of any
    base (glossy or diffuse, value, roughness), 1 / mean RMSE (1/W) of the material it
    makes under `encoding`, exactly as `fitmat fit`'s grid search scores it. For agents
    and optimizers that drive the choice from outside."""

    _destroy = staticmethod(lib.fm_base_problem_destroy)

    def __init__(self, dataset, grid=16, encoding="u8", glossy="simple_glossy", diffuse_model="fujii"):
        self.dataset = dataset
        options = fit_options(grid=grid, encoding=encoding, glossy=glossy, diffuse_model=diffuse_model, folds=0)
        ptr = ctypes.c_void_p()
        _check(lib.fm_base_problem_create(ctypes.byref(ptr), dataset.context.handle, dataset.handle, ctypes.byref(options)))
        self._own(ptr)
        steps, n, limit = ctypes.c_size_t(), ctypes.c_int(), ctypes.c_int()
        _check(lib.fm_base_problem_shape(ctypes.byref(steps), ctypes.byref(n), ctypes.byref(limit), self.handle))
        self.shape = (steps.value, n.value, n.value)
        self.step_limit = limit.value
        ref = np.empty(self.shape)
        _check(lib.fm_base_problem_reference(ref.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), self.handle))
        self.reference = ref
        ref.flags.writeable = False

    def evaluate(self, glossy, value, roughness, power=False):
        """Rewards of the bases given by three arrays (broadcast to one shape), in one
        batch; with power=True also each base's simulated grids before the factors,
        [..., steps, n, n] W (NaN where no return is expected)."""
        arrays = np.broadcast_arrays(np.asarray(glossy), np.asarray(value, dtype=float), np.asarray(roughness, dtype=float))
        shape = arrays[0].shape
        count = arrays[0].size
        bases = (_lib.Base * max(1, count))()
        for k, (g, v, r) in enumerate(zip(*(a.ravel() for a in arrays))):
            bases[k] = _lib.Base(glossy=int(bool(g)), value=float(v), roughness=float(r))
        rewards = np.empty(count)
        sim = np.empty((count,) + self.shape, np.float32) if power else None
        _check(lib.fm_base_problem_evaluate(rewards.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                                            sim.ctypes.data_as(ctypes.POINTER(ctypes.c_float)) if power else None,
                                            self.handle, bases, count))
        rewards = rewards.reshape(shape)
        return (rewards, sim.reshape(shape + self.shape)) if power else rewards


def fit(dataset, grid=16, encoding="float", optimizer="neldermead", folds=5, smoothing_deg=0.0, correct=False, glossy="simple_glossy",
        diffuse_model="fujii", base="physical"):
    """Fits a material to the dataset (paper sections 4.2-4.3): (Material, FitReport: fit.json as a dict with typed views).
    correct=True diagnoses first and fits under the sensor and geometry corrections found,
    as `fitmat fit` does by default. glossy: simple_glossy, ggx or beckmann; diffuse_model:
    fujii (MDL SDK 2024.1+) or classic (up to 2024.0). base: physical (the sample's physical
    model, the factors its residual) or single (the paper's one-family base)."""
    o = fit_options(grid=grid, encoding=encoding, optimizer=optimizer, folds=folds, smoothing_deg=smoothing_deg, correct=correct,
                    glossy=glossy, diffuse_model=diffuse_model, base=base)
    ptr, rep = ctypes.c_void_p(), ctypes.c_void_p()
    _check(lib.fm_fit(ctypes.byref(ptr), ctypes.byref(rep), dataset.context.handle, dataset.handle, ctypes.byref(o)), dataset.context)
    return Material._adopt(ptr), FitReport(json.loads(_take_string(rep)))


def simulate(material, experiment, out, noise=False, seed=1, threshold_digits=None, context=None):
    """Scans the material under `experiment` (experiment.json's text, a dict or a path)
    and writes a fitmat-scan/1 dataset to `out`; returns Dataset(out). threshold_digits:
    the detection threshold (None: every hit returns)."""
    context = context or Context("cpu")
    name = None
    if isinstance(experiment, dict):
        text = json.dumps(experiment)
    elif isinstance(experiment, str) and experiment.lstrip().startswith("{"):
        text = experiment
    else:
        with open(experiment, encoding="utf-8") as f:
            text = f.read()
        name = _path(experiment)
    o = _lib.SimulateOptions(struct_size=ctypes.sizeof(_lib.SimulateOptions), noise=1 if noise else 0, seed=seed,
                             threshold_digits=-1.0 if threshold_digits is None else float(threshold_digits), experiment_name=name)
    _check(lib.fm_simulate(None, context.handle, material.handle, text.encode(), _path(out), ctypes.byref(o)))
    return Dataset(out, context)


def compare(material, measured, simulated):
    """How well the material's simulation `simulated` (a Dataset) predicts the Dataset
    `measured` of the same experiment, as `fitmat simulate --compare` reports it: a dict
    of grid, step_limit, mre, rmse_w (W), mae_w (W) and the material's corrections."""
    p = ctypes.c_void_p()
    _check(lib.fm_compare(ctypes.byref(p), material.handle, measured.handle, simulated.handle))
    return json.loads(_take_string(p))


def diagnose(dataset, grid=16, folds=5, effects=None, families=None, min_gain=0.0, report=None):
    """What the simulation gets wrong (docs/method.md), as a Diagnosis (the dict of
    `fitmat diagnose --json`, with typed views). `effects`:
    the candidate effects to try (default: all, see effects()); `families`: the base
    families the baseline tries (default: all five); `report`: a folder for report.html."""
    names = ",".join(effects).encode() if effects else None
    fams = ",".join(families).encode() if families else None
    o = _lib.DiagnoseOptions(struct_size=ctypes.sizeof(_lib.DiagnoseOptions), grid=grid, folds=folds, effects=names, families=fams,
                             min_gain=min_gain, report_folder=_path(report) if report else None)
    p = ctypes.c_void_p()
    _check(lib.fm_diagnose(ctypes.byref(p), dataset.context.handle, dataset.handle, ctypes.byref(o)), dataset.context)
    return Diagnosis(json.loads(_take_string(p)))


def effects():
    """The candidate effects diagnose() knows: a list of {"name", "meaning", "parameters"}."""
    p = ctypes.c_void_p()
    _check(lib.fm_diagnose_effects(ctypes.byref(p)))
    return json.loads(_take_string(p))


def batch(datasets, out, **options):
    """`fitmat batch` as Dask tasks, one per dataset (fitmat.cluster.batch, which documents
    the options): a LocalCluster here unless `client=` or `scheduler=` names another."""
    from .cluster import batch as run

    return run(datasets, out, **options)
