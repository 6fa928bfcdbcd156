"""The scene of a command line: built from its scene options (``vessel`` or a validation
scene), from ``--config FILE``, or, for ``sweep`` and ``ensemble run``, the keywords of
``scenes.vessel`` every member is built with; ``--set`` changes its params."""

from __future__ import annotations

import math

from sphjax.cli.exits import UsageError
from sphjax.cli.options import _flags

QUICK = {"dx": 2e-6, "dt": None, "t_end": 0.03, "re": 0.03}  # a thrombus forms by ~0.02 s

VESSEL_OPTIONS = (
    "re",
    "dx",
    "quick",
    "no_platelets",
    "paper_rules",
    "seed",
    "tau_act",
    "pulse_amplitude",
    "pulse_period",
    "inlet_profile",
    "stenosis",
    "eccentricity",
)
CHANNEL_OPTIONS = ("resolution",)

NUMERICS_OPTIONS = ("inertia", "density_diffusion")  # Numerics fields of every scene
SHAPING = VESSEL_OPTIONS + CHANNEL_OPTIONS + NUMERICS_OPTIONS + ("dt", "force")


def _uses_only(args, scene: str) -> None:
    """Refuse options the scene does not use, naming the ones it does."""

    vessel = scene == "vessel"
    unused = _flags(args, CHANNEL_OPTIONS if vessel else VESSEL_OPTIONS)
    if unused:
        own = VESSEL_OPTIONS if vessel else CHANNEL_OPTIONS
        raise UsageError(
            f"{scene} does not use {' '.join(unused)}: its scene options are "
            f"{' '.join(f'--{k.replace(chr(95), chr(45))}' for k in own)}, --dt and --force"
        )


def _numerics(args) -> dict:
    """The ``Numerics`` fields the command line gives (``NUMERICS_OPTIONS``)."""
    return {k: getattr(args, k) for k in NUMERICS_OPTIONS if getattr(args, k) is not None}


def _vessel_scene(args):
    from sphjax import scenes

    _uses_only(args, "vessel")
    kw = {"re": (QUICK["re"] if args.quick else 0.01) if args.re is None else args.re}
    if args.quick:
        kw.update(dx=QUICK["dx"], dt=QUICK["dt"])
    if args.dx is not None:
        kw["dx"] = args.dx
    if args.dt is not None:
        kw["dt"] = args.dt
    if args.no_platelets:
        kw["platelet_density"] = None
    if args.paper_rules:
        kw["paper_rules"] = True
    if args.seed is not None:
        kw["seed"] = args.seed
    if args.tau_act is not None:
        kw["tau_act"] = args.tau_act
    kw.update(_stenosis(args))
    if (args.pulse_amplitude is None) != (args.pulse_period is None):
        raise UsageError("a pulsatile inflow needs both --pulse-amplitude and --pulse-period")
    if args.pulse_period is not None:
        kw.update(pulse_amplitude=args.pulse_amplitude, pulse_period=args.pulse_period)
    if args.inlet_profile is not None:
        kw["inlet_profile"] = args.inlet_profile
    if args.force:
        kw["force"] = True
    kw.update(_numerics(args))
    rest = _vessel_settings(kw, _settings(args))
    return _with_params(scenes.vessel(**kw), rest)


def _other_scene(args):
    from sphjax import scenes

    _uses_only(args, args.scene)
    kw = {}
    if args.resolution:
        kw["resolution"] = args.resolution
    if args.dt is not None:
        kw["dt"] = args.dt
    if args.force:
        kw["force"] = True
    kw.update(_numerics(args))
    return _with_params(scenes.SCENES[args.scene](**kw), _settings(args))


def _config_scene(args):
    """The scene and [run] settings of ``--config FILE``; scene options would be ambiguous."""
    from sphjax.running import config

    given = [f"--{k.replace('_', '-')}" for k in SHAPING if getattr(args, k) not in (None, False)]
    if args.scene is not None or given:
        extra = " ".join(([args.scene] if args.scene else []) + given)
        raise UsageError(
            f"--config gives the whole scene: drop {extra} (edit {args.config} instead)"
        )
    run = config.run_settings(args.config)  # its [run] first: a file with only a bad one
    return _with_params(config.load(args.config), _settings(args)), run


def _vessel_keywords(args, verb: str) -> dict:
    """The keywords of ``scenes.vessel`` that ``sweep`` and ``ensemble run`` take from the
    command line (every member is built with them; its Re comes from --re)."""

    kw = {}
    if args.quick:
        kw.update(dx=QUICK["dx"], dt=QUICK["dt"])
    for name in ("dx", "dt", "length", "width"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    if args.injury is not None:
        kw.update(injury_start=args.injury[0], injury_length=args.injury[1])
    if args.platelet_fraction is not None:
        kw["platelet_fraction"] = args.platelet_fraction
    if args.platelet_area is not None:
        kw["platelet_area"] = args.platelet_area
    if args.paper_rules:
        kw["paper_rules"] = True
    if args.tau_act is not None:
        kw["tau_act"] = args.tau_act
    kw.update(_stenosis(args))
    if args.inlet_profile is not None:
        kw["inlet_profile"] = args.inlet_profile
    if args.force:
        kw["force"] = True
    kw.update(_numerics(args))
    rest = _vessel_settings(kw, _settings(args))
    if rest:
        raise UsageError(
            f"{verb}: --set {' '.join(rest)} is not a keyword of sphjax.scenes.vessel, which "
            f"builds every member (inlet_velocity comes from --re): drop it"
        )
    return kw


def _stenosis(args) -> dict:
    """``vessel``'s keyword arguments of ``--stenosis`` and ``--eccentricity``."""

    if args.eccentricity is not None and not args.stenosis:
        raise UsageError(
            "--eccentricity shares a stenosis between the walls: give --stenosis S > 0"
        )
    kw = {} if args.stenosis is None else {"stenosis": args.stenosis}
    if args.eccentricity is not None:
        kw["stenosis_eccentricity"] = args.eccentricity
    return kw


def _settings(args) -> dict[str, float]:
    """The ``--set NAME=VALUE`` of the command line as {NAME: VALUE}, the last value of a
    name counting; a NAME that is not a number field of ``Params`` (``body_force``, a pair,
    is not one), or a VALUE that is not a finite number, is refused."""
    from sphjax.state import Params

    names = [k for k, v in Params._field_defaults.items() if isinstance(v, float)]
    return dict(_setting(item, names) for item in args.set or ())


def _setting(item: str, names: list[str]) -> tuple[str, float]:
    """(NAME, VALUE) of one ``--set NAME=VALUE``, NAME one of ``names``, else SceneError."""

    name, _, text = item.partition("=")
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if name in names and math.isfinite(value):
        return name, value
    why = f"{text!r} is not a finite number" if name in names else f"no Params field {name!r}"
    raise UsageError(
        f"--set {item}: {why}; give NAME=VALUE, VALUE in SI units, NAME one of {' '.join(names)}"
    )


def _vessel_settings(kw: dict, settings: dict) -> dict:
    """Put the settings that are keywords of ``scenes.vessel`` into its ``kw``, so that the
    vessel is built with them (its velocity scale, c0 and dt follow from them); return the
    others. A value given by its own option too is refused."""
    import inspect

    from sphjax import scenes

    own = inspect.signature(scenes.vessel).parameters
    rest = {}
    for name, value in settings.items():
        if name not in own:
            rest[name] = value
        elif name in kw:
            option = f"--{name.replace('_', '-')}"
            raise UsageError(f"{name} is given by {option} and by --set {name}: keep one")
        else:
            kw[name] = value
    return rest


def _with_params(scene, settings: dict):
    """``scene`` with the ``settings`` replacing fields of its params (validated again)."""
    if not settings:
        return scene
    return scene.replace(params=scene.params._replace(**settings))
