"""Loading libfitmat.so and declaring every C prototype, in one table."""
import ctypes
import os
from pathlib import Path

_here = Path(__file__).resolve().parent


def _candidates():
    env = os.environ.get("FITMAT_LIBRARY")
    if env:
        yield Path(env)
        return
    # An editable install from the repository (the README's set-up) finds the build.
    root = _here.parent.parent.parent
    for build in sorted(root.glob("build*")):
        yield build / "capi" / "libfitmat.so"
    yield Path("libfitmat.so")  # the loader's own search path (an installed library)


def _load():
    tried = []
    for path in _candidates():
        if path.is_absolute() and not path.exists():
            tried.append(str(path))
            continue
        try:
            return ctypes.CDLL(str(path))
        except OSError as e:
            tried.append(f"{path} ({e})")
    raise ImportError("fitmat: libfitmat.so not found; build it (scripts/build.sh) or set FITMAT_LIBRARY. Tried: " + "; ".join(tried))


lib = _load()

c_int, c_size, c_double, c_float, c_char_p, c_void_p = ctypes.c_int, ctypes.c_size_t, ctypes.c_double, ctypes.c_float, ctypes.c_char_p, ctypes.c_void_p
P = ctypes.POINTER
LOG_FN = ctypes.CFUNCTYPE(None, c_void_p, c_int, c_char_p)
PROGRESS_FN = ctypes.CFUNCTYPE(c_int, c_void_p, c_char_p, c_double)


class ContextOptions(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_uint32), ("backend", c_int), ("device_index", c_int), ("log", LOG_FN), ("log_user", c_void_p),
                ("progress", PROGRESS_FN), ("progress_user", c_void_p)]


class StepPoints(ctypes.Structure):
    _fields_ = [("xyzd", P(c_float)), ("count", c_size)]


class Grids(ctypes.Structure):
    _fields_ = [("steps", c_size), ("n", c_size), ("power", P(c_double)), ("theta_deg", P(c_double)),
                ("missing_fraction", P(c_double)), ("hits", P(ctypes.c_int32)), ("angle_deg", P(c_double)), ("step_limit", c_int)]


class FitOptions(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_uint32), ("grid", c_int), ("encoding", c_int), ("optimizer", c_char_p), ("folds", c_int),
                ("smoothing_deg", c_double), ("correct", c_int), ("glossy", c_char_p), ("classic_diffuse", c_int),
                ("single_base", c_int)]


class DiagnoseOptions(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_uint32), ("grid", c_int), ("folds", c_int), ("effects", c_char_p), ("families", c_char_p),
                ("min_gain", c_double), ("report_folder", c_char_p)]


class SimulateOptions(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_uint32), ("noise", c_int), ("seed", ctypes.c_uint64), ("threshold_digits", c_double),
                ("experiment_name", c_char_p)]


class Base(ctypes.Structure):
    _fields_ = [("glossy", c_int), ("value", c_double), ("roughness", c_double)]


# name: (restype, argtypes). Every function the bindings call is declared here.
PROTOTYPES = {
    "fm_version": (None, [P(c_int), P(c_int), P(c_int)]),
    "fm_version_string": (c_char_p, []),
    "fm_last_error": (c_char_p, []),
    "fm_free": (None, [c_void_p]),
    "fm_context_create": (c_int, [P(c_void_p), P(ContextOptions)]),
    "fm_context_destroy": (None, [c_void_p]),
    "fm_context_device": (c_int, [P(c_char_p), P(c_char_p), c_void_p]),
    "fm_scan_open": (c_int, [P(c_void_p), c_void_p, c_char_p]),
    "fm_scan_from_memory": (c_int, [P(c_void_p), c_void_p, c_char_p, P(StepPoints), c_size]),
    "fm_scan_destroy": (None, [c_void_p]),
    "fm_scan_steps": (c_int, [P(c_size), c_void_p]),
    "fm_scan_material": (c_int, [P(c_char_p), c_void_p]),
    "fm_scan_grids": (c_int, [P(Grids), c_void_p, c_int, c_int]),
    "fm_scan_grids_json": (c_int, [P(c_void_p), c_void_p, c_int]),
    "fm_scan_grid_figures": (c_int, [c_void_p, c_int, c_char_p]),
    "fm_grids_release": (None, [P(Grids)]),
    "fm_fit": (c_int, [P(c_void_p), P(c_void_p), c_void_p, c_void_p, P(FitOptions)]),
    "fm_fit_folder": (c_int, [P(c_void_p), c_void_p, c_void_p, P(FitOptions), c_char_p]),
    "fm_base_problem_create": (c_int, [P(c_void_p), c_void_p, c_void_p, P(FitOptions)]),
    "fm_base_problem_destroy": (None, [c_void_p]),
    "fm_base_problem_shape": (c_int, [P(c_size), P(c_int), P(c_int), c_void_p]),
    "fm_base_problem_reference": (c_int, [P(c_double), c_void_p]),
    "fm_base_problem_evaluate": (c_int, [P(c_double), P(c_float), c_void_p, P(Base), c_size]),
    "fm_material_load": (c_int, [P(c_void_p), c_char_p]),
    "fm_material_save": (c_int, [c_void_p, c_char_p]),
    "fm_material_mdl": (c_int, [P(c_void_p), c_void_p]),
    "fm_material_destroy": (None, [c_void_p]),
    "fm_material_grid": (c_int, [P(c_int), c_void_p]),
    "fm_material_name": (c_int, [P(c_char_p), c_void_p]),
    "fm_material_evaluate": (c_int, [P(c_float), P(c_float), c_void_p, c_void_p, P(c_float), P(c_float), P(c_float), P(c_float), c_size]),
    "fm_simulate": (c_int, [P(c_size), c_void_p, c_void_p, c_char_p, c_char_p, P(SimulateOptions)]),
    "fm_compare": (c_int, [P(c_void_p), c_void_p, c_void_p, c_void_p]),
    "fm_diagnose": (c_int, [P(c_void_p), c_void_p, c_void_p, P(DiagnoseOptions)]),
    "fm_diagnose_effects": (c_int, [P(c_void_p)]),
    "fm_batch_plan": (c_int, [P(c_void_p), P(c_char_p), c_size]),
    "fm_batch_fit": (c_int, [P(c_void_p), c_void_p, c_char_p, c_char_p, c_char_p, P(FitOptions), c_int]),
    "fm_batch_index": (c_int, [c_char_p, c_char_p]),
}

for _name, (_res, _args) in PROTOTYPES.items():
    _f = getattr(lib, _name)
    _f.restype = _res
    _f.argtypes = _args
