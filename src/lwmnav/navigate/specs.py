"""Navigators from their command-line specs (``--navigators``): the one parser.

``oracle``, ``still``, ``ahead[:stop_m=D]``, ``planner:RUN_DIR[:contact_weight=λ]``,
``policy:RUN_DIR``, ``bc:RUN_DIR``, ``nomad:RUN_DIR``, ``onnx:FILE.onnx[:threads=N]``, and the
wrappers ``reflex:SPEC``, ``memory:SPEC``, ``search:SPEC`` and ``blindfold:SPEC`` (the
no-vision ablation), each optionally prefixed with ``NAME=``. A planner, BC or NoMaD run
folder with an ``arrival.json`` (``lwmnav calibrate arrival``) gets its arrival decision;
``:arrival=watch`` after one reads its arrival signal with every answer and never stops.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from lwmnav.config import ConfigError
from lwmnav.models.registry import Precision, load_policy_model, load_scorer
from lwmnav.navigate.api import Blindfold, Navigator
from lwmnav.arrival import ArrivalRule, WatchOnly, read_rule
from lwmnav.navigate.goal_memory import GoalMemory
from lwmnav.navigate.learned import PlannerNavigator, PolicyNavigator
from lwmnav.navigate.onnx import OnnxNavigator
from lwmnav.navigate.privileged import AheadNavigator, OracleNavigator, StillNavigator
from lwmnav.navigate.reflex import BumperReflex
from lwmnav.navigate.search import GoalSearch
from lwmnav.pretrained import resolve_run
from lwmnav.runs import RunDir


NAVIGATOR_SPECS = (
    "oracle",
    "still",
    "ahead[:stop_m=D]",
    "planner:RUN_DIR[:contact_weight=λ][:consecutive=N][:arrival=watch]",
    "policy:RUN_DIR",
    "bc:RUN_DIR[:consecutive=N][:arrival=watch]",
    "nomad:RUN_DIR[:consecutive=N][:seed=N][:arrival=watch]",
    "onnx:FILE.onnx[:threads=N][:seed=N]",
    "reflex[:escape_deg=D][:escape_m=M]:SPEC",
    "memory[:gate_deg=D][:steps=N]:SPEC",
    "search[:patience=N][:searches=N]:SPEC",
    "blindfold:SPEC",
)
_POLICY_KINDS = ("policy", "bc", "nomad")


def _spec_error(spec: str, why: str) -> ConfigError:
    return ConfigError(
        f"navigator spec {spec!r}: {why}. Valid forms: {', '.join(NAVIGATOR_SPECS)}, each optionally "
        f"prefixed with NAME= (e.g. lwm-planner=planner:runs/demo/wm)"
    )


def split_name(spec: str) -> tuple[str, str]:
    """``NAME=SPEC`` → (NAME, SPEC); a spec without a name → ("", SPEC). An '=' after the first
    ':' belongs to the spec (a run folder or an option may hold one)."""
    raw = spec.strip()
    if "=" in raw and ":" not in raw.split("=", 1)[0]:
        name, raw = (part.strip() for part in raw.split("=", 1))
        if not name:
            raise _spec_error(spec, "the name before '=' is empty")
        return name, raw
    return "", raw


def build_navigator(spec: str, device: str = "cpu", *, robot_radius_m: float = 0.25, precision: Precision = "float32",
                    fov_deg: float = 90.0, median_path_m: float | None = None) -> tuple[str, Navigator]:
    """A navigator from its spec, and its name.

    Specs: ``oracle``, ``still``, ``ahead[:stop_m=D]`` (blind, straight ahead; STOP after D m of
    odometry), ``planner:RUN_DIR`` (a
    world-model run folder from ``lwmnav train wm``, ``train dino-wm`` or ``train nwm``: its
    model and candidate set;
    ``planner:RUN_DIR:contact_weight=0`` plans an LWM with an event head by another λ, 0 by
    compatibility alone), ``policy:RUN_DIR`` / ``bc:RUN_DIR`` /
    ``nomad:RUN_DIR`` (a policy run folder, loaded by
    :func:`lwmnav.models.registry.load_policy_model`), ``onnx:FILE.onnx[:threads=N]`` (a file
    from ``lwmnav export onnx``, run by onnxruntime), ``reflex:SPEC`` (that navigator with a
    bumper reflex, :class:`lwmnav.navigate.reflex.BumperReflex`; ``reflex:escape_deg=90:SPEC`` and
    ``escape_m=`` set its escape), ``memory:SPEC`` (the planner of SPEC with a goal
    remembered by odometry while out of view, :class:`lwmnav.navigate.goal_memory.GoalMemory`;
    ``memory:gate_deg=30:steps=20:SPEC`` sets it), ``search:SPEC`` (goal search around a
    planner, BC or NoMaD, :class:`lwmnav.navigate.search.GoalSearch`, in steps of ``fov_deg``),
    ``blindfold:SPEC`` (the no-vision ablation: SPEC sees a fixed grey image,
    :class:`lwmnav.navigate.api.Blindfold`). ``NAME=SPEC`` names it; the default name
    is ``oracle``, ``still``, ``ahead`` or ``KIND:<run folder name>``. ``precision`` is that of an LWM
    planner (:func:`lwmnav.models.registry.load_scorer`).
    """
    name, raw = split_name(spec)
    kind, _, arg = raw.partition(":")
    kind = kind.strip().lower()
    options = {"device": device, "robot_radius_m": robot_radius_m, "precision": precision, "fov_deg": fov_deg,
               "median_path_m": median_path_m}
    if kind in _WRAPPERS:
        return _WRAPPERS[kind](spec, name, arg, options)
    if kind == "ahead" and arg.strip().startswith("stop_m="):
        return name or "ahead", _ahead_navigator(spec, arg.strip().split("=", 1)[1].strip(), median_path_m)
    if kind in ("oracle", "still", "ahead"):
        if arg:
            raise _spec_error(spec, f"`{kind}` takes no run folder")
        nav: Navigator = (OracleNavigator(robot_radius_m=robot_radius_m) if kind == "oracle"
                          else StillNavigator() if kind == "still" else AheadNavigator())
        return name or kind, nav
    if kind == "onnx":
        return _onnx_navigator(spec, name, arg)
    if kind not in ("planner", *_POLICY_KINDS):
        raise _spec_error(spec, f"unknown navigator kind {kind!r}")
    arg, found = _learned_options(spec, kind, arg)
    arrival_mode, seed, consecutive, contact_weight = (found[k] for k in ("arrival", "seed", "consecutive", "contact_weight"))
    run_dir = resolve_run(arg)  # pretrained/NAME: a shipped model's folder, checked (lwmnav.pretrained)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"navigator spec {spec!r}: run folder {run_dir} does not exist")
    default_name = f"{kind}:{run_dir.name}"
    run = RunDir(run_dir)
    if kind == "planner":
        model, _ = load_scorer(run_dir, precision)  # the LWM, DINO-WM or NWM of the run folder
        candidates = run.candidates()
        if contact_weight is not None and not getattr(getattr(model, "cfg", None), "event_head", False):
            raise _spec_error(spec, f"contact_weight needs an LWM with an event head; {run_dir} has none")
        arrival = _arrival(spec, run_dir, model, "still_distance", "still_compatibility", consecutive, arrival_mode)
        return name or default_name, PlannerNavigator(model, candidates, device, run.crop_aspect, contact_weight, arrival=arrival)
    policy = load_policy_model(run_dir)
    arrival = _arrival(spec, run_dir, policy, "predict_distance", "distance_head", consecutive, arrival_mode)
    return name or default_name, PolicyNavigator(policy, device, run.crop_aspect, arrival=arrival, seed=seed)


def _learned_options(spec: str, kind: str, arg: str) -> tuple[str, dict]:
    """``RUN_DIR[:contact_weight=λ][:consecutive=N][:seed=N][:arrival=watch]`` of a planner, policy,
    BC or NoMaD spec → (RUN_DIR, its options, checked): the one reader of them, for the builder
    and for :func:`named_paths`."""
    if not arg.strip():
        raise _spec_error(spec, f"`{kind}` needs a run folder after the colon")
    # arrival=watch: the arrival signal is read with every answer and never obeyed (closed-loop calibration's rollouts)
    arg, arrival_mode = trailing_option(arg, "arrival")
    if arrival_mode not in (None, "watch") or (arrival_mode and kind == "policy"):
        raise _spec_error(spec, f"arrival=watch is the one arrival option, for planner, bc and nomad; got {arrival_mode!r} for {kind}")
    seed = None
    if kind == "nomad":
        # the reverse process's noise from np.random.default_rng(seed), as an exported NoMaD draws it
        # (onnx:FILE:seed=N): the same seed, the same waypoints in both (None: torch's generator)
        arg, seed = _seed_option(spec, arg)
    arg, consecutive = trailing_option(arg, "consecutive")  # the arrival rule's answers in a row, overriding its file's
    if consecutive is not None and not (consecutive.isdigit() and int(consecutive) >= 1):
        raise _spec_error(spec, f"consecutive must be an integer ≥ 1, got {consecutive!r}")
    contact_weight = None
    if kind == "planner":
        arg, value = trailing_option(arg, "contact_weight")
        if value is not None:
            try:
                contact_weight = float(value)
            except ValueError:
                raise _spec_error(spec, f"contact_weight must be a number ≥ 0, got {value!r}") from None
            if contact_weight < 0:
                raise _spec_error(spec, f"contact_weight must be ≥ 0, got {contact_weight}")
    return arg.strip(), {"arrival": arrival_mode, "seed": seed, "consecutive": consecutive, "contact_weight": contact_weight}


def _arrival(spec: str, run_dir: Path, model: object, reader: str, signal: str, consecutive: str | None,
             mode: str | None) -> ArrivalRule | WatchOnly | None:
    """The navigator's arrival decision: the run folder's rule, or with ``arrival=watch`` one that
    reads ``signal`` and never stops; None for a model without the signal."""
    if not hasattr(model, reader):
        if mode == "watch":
            raise _spec_error(spec, f"arrival=watch reads {signal!r}, and the model of {run_dir} has none")
        return None
    if mode == "watch":
        if consecutive is not None:
            raise _spec_error(spec, "arrival=watch never stops, so consecutive has nothing to set")
        return WatchOnly(signal)
    return _rule(spec, run_dir, model, signal, consecutive)


def _rule(spec: str, run_dir: Path, model: object, signal: str, consecutive: str | None) -> ArrivalRule | None:
    """The run folder's arrival rule (``arrival.json``), with ``consecutive`` from the spec where it gives one."""
    rule = read_rule(run_dir, signal, model)
    if consecutive is None:
        return rule
    if rule is None:
        raise _spec_error(spec, f"consecutive sets the arrival rule, and {run_dir} has none (`lwmnav calibrate arrival --run {run_dir}`)")
    return dataclasses.replace(rule, consecutive=int(consecutive))


def _ahead_navigator(spec: str, value: str, median_path_m: float | None) -> AheadNavigator:
    """``ahead:stop_m=D``, or ``stop_m=median``: the median shortest path of the benchmark's
    episodes (``median_path_m``, which ``eval nav`` passes)."""
    if value == "median":
        if median_path_m is None:
            raise _spec_error(spec, "stop_m=median needs the benchmark's episodes (eval nav gives it); name a distance instead")
        stop_m = median_path_m
    else:
        try:
            stop_m = float(value)
        except ValueError:
            raise _spec_error(spec, f"stop_m must be a number or median, got {value!r}") from None
    try:
        return AheadNavigator(stop_m)
    except ValueError as exc:
        raise _spec_error(spec, str(exc)) from None


def trailing_option(arg: str, key: str) -> tuple[str, str | None]:
    """``REST:key=VALUE`` → (REST, VALUE); anything else → (arg, None). The one reader of a
    spec's trailing options, here and in topomap mode's specs (lwmnav.topomap.benchmark)."""
    rest, _, option = arg.rpartition(":")
    if rest and option.strip().startswith(f"{key}="):
        return rest, option.split("=", 1)[1].strip()
    return arg, None


def _reflex_navigator(spec: str, name: str, arg: str, options: dict) -> tuple[str, Navigator]:
    """``reflex[:escape_deg=D][:escape_m=M]:SPEC``: the navigator of SPEC with a bumper reflex.
    Its options lead, because SPEC may end in options of its own."""
    found, arg = _leading_options(spec, "reflex", arg, _WRAPPER_OPTIONS["reflex"])
    inner_name, inner = build_navigator(arg, **options)
    try:
        return name or f"reflex:{inner_name}", BumperReflex(inner, **found)
    except ValueError as exc:
        raise _spec_error(spec, str(exc)) from None


def _memory_navigator(spec: str, name: str, arg: str, options: dict) -> tuple[str, Navigator]:
    """``memory[:gate_deg=D][:steps=N]:SPEC``: the planner of SPEC with a goal memory
    (:class:`lwmnav.navigate.goal_memory.GoalMemory`)."""
    found, arg = _leading_options(spec, "memory", arg, _WRAPPER_OPTIONS["memory"])
    inner_name, inner = build_navigator(arg, **options)
    if not isinstance(inner, PlannerNavigator):
        raise _spec_error(spec, f"`memory` remembers a world model's goal estimate, so it wraps a planner "
                                f"(planner:RUN_DIR); {arg.strip()!r} is a {type(inner).__name__}")
    try:
        inner.memory = GoalMemory(**found)
    except ValueError as exc:
        raise _spec_error(spec, str(exc)) from None
    return name or f"memory:{inner_name}", inner


def _search_navigator(spec: str, name: str, arg: str, options: dict) -> tuple[str, Navigator]:
    """``search[:patience=N][:searches=N]:SPEC``: goal search around the navigator of SPEC."""
    found, arg = _leading_options(spec, "search", arg, _WRAPPER_OPTIONS["search"])
    inner_name, inner = build_navigator(arg, **options)
    try:
        return name or f"search:{inner_name}", GoalSearch(inner, fov_deg=options["fov_deg"], **found)
    except ValueError as exc:
        raise _spec_error(spec, str(exc)) from None


def _blindfold_navigator(spec: str, name: str, arg: str, options: dict) -> tuple[str, Navigator]:
    """``blindfold:SPEC``: the no-vision ablation of the navigator of SPEC."""
    if not arg.strip():
        raise _spec_error(spec, "`blindfold` needs the spec of the navigator it wraps after the colon")
    inner_name, inner = build_navigator(arg, **options)
    return name or f"blindfold:{inner_name}", Blindfold(inner)


_WRAPPERS = {"reflex": _reflex_navigator, "memory": _memory_navigator, "search": _search_navigator,
             "blindfold": _blindfold_navigator}
#: each wrapper's leading options and their types
_WRAPPER_OPTIONS: dict[str, dict[str, type]] = {
    "reflex": {"escape_deg": float, "escape_m": float},
    "memory": {"gate_deg": float, "steps": int},
    "search": {"patience": int, "searches": int},
    "blindfold": {},
}


def named_paths(spec: str) -> list[Path]:
    """The run folder or ONNX file a navigator spec names, through its wrappers, read as
    :func:`build_navigator` reads it (``pretrained/NAME`` and ``pretrained:NAME`` resolved to the
    shipped folder); [] for ``oracle``, ``still`` and ``ahead``. Nothing is loaded; a malformed
    spec raises the builder's error."""
    _, raw = split_name(spec)
    kind, _, arg = raw.partition(":")
    kind = kind.strip().lower()
    if kind in _WRAPPERS:
        _, inner = _leading_options(spec, kind, arg, _WRAPPER_OPTIONS[kind])
        return named_paths(inner)
    if kind == "onnx":
        return [_onnx_options(spec, arg)[0]]
    if kind in ("planner", *_POLICY_KINDS):
        return [resolve_run(_learned_options(spec, kind, arg)[0])]
    return []


def _leading_options(spec: str, kind: str, arg: str, types: dict[str, type]) -> tuple[dict, str]:
    """``key=VALUE:…:SPEC`` → ({key: VALUE}, SPEC) for the keys of ``types``. A wrapper's
    options lead, because the SPEC it wraps may end in options of its own."""
    options = {}
    while True:
        option, _, rest = arg.partition(":")
        key, _, value = option.strip().partition("=")
        if key not in types:
            break
        try:
            options[key] = types[key](value)
        except ValueError:
            kind_of = "an integer" if types[key] is int else "a number"
            raise _spec_error(spec, f"{key} must be {kind_of}, got {value!r}") from None
        arg = rest
    if not arg.strip():
        raise _spec_error(spec, f"`{kind}` needs the spec of the navigator it wraps after the colon")
    return options, arg


def _seed_option(spec: str, arg: str) -> tuple[str, int | None]:
    arg, value = trailing_option(arg, "seed")
    if value is None:
        return arg, None
    if not value.isdigit():
        raise _spec_error(spec, f"seed must be an integer ≥ 0, got {value!r}")
    return arg, int(value)


def _onnx_options(spec: str, arg: str) -> tuple[Path, int | None, int]:
    """``FILE[:threads=N][:seed=N]`` → (FILE, threads or None, seed, default 0), checked."""
    threads = None
    arg, seed = _seed_option(spec, arg)
    arg, value = trailing_option(arg, "threads")
    if value is not None:
        if not value.isdigit() or int(value) < 1:
            raise _spec_error(spec, f"threads must be an integer ≥ 1, got {value!r}")
        threads = int(value)
    if not arg.strip():
        raise _spec_error(spec, "`onnx` needs a .onnx file after the colon")
    return Path(arg.strip()), threads, 0 if seed is None else seed


def _onnx_navigator(spec: str, name: str, arg: str) -> tuple[str, Navigator]:
    """``onnx:FILE[:threads=N][:seed=N]``: N onnxruntime intra-op threads (default: one per
    physical core); an exported NoMaD's noise seed (default 0)."""
    file, threads, seed = _onnx_options(spec, arg)
    if not file.is_file():
        raise FileNotFoundError(f"navigator spec {spec!r}: ONNX file {file} does not exist")
    return name or f"onnx:{file.stem}", OnnxNavigator(file, intra_op_threads=threads, seed=seed)


__all__ = ["NAVIGATOR_SPECS", "build_navigator", "named_paths", "split_name", "trailing_option"]
