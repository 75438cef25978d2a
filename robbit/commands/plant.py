"""``robbit plant``: the plant file, everything physical the simulation assumes.

``robbit plant --default`` prints today's robot as a plant file (every field commented
with its unit and range); ``robbit plant --check FILE`` reads one and says how it differs.
``plant_scenario``, ``simulate_plant`` and ``sweep_robot`` are the ``--plant FILE``
options of ``robbit hil`` / ``rig``, ``robbit simulate`` and ``robbit sweep``: a refused
file is one line, exit 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from robbit.commands.exits import EXIT_OK, EXIT_USAGE

if TYPE_CHECKING:
    from hil.scenario import Scenario
    from robbit.commands.args import SubParsers
    from sim_plant.plant_file import PlantFile

HEADER = """Robbit plant file: everything physical the simulation assumes (robbit plant --default).
Units are in the names; each comment gives the unit in [], the quantity and the allowed range.
A file may give any of these fields; the others keep the values below (today's robot).
Use it with: robbit hil --plant FILE, robbit rig --plant FILE, robbit simulate --plant FILE,
robbit sweep --plant FILE (its [robot])."""

PLANT_HELP = ("plant file (TOML) of the simulated robot: masses, inertias, friction, motor, brake servo, "
              "encoder; `robbit plant --default` prints one (default: the built-in robot)")


def add_parsers(subparsers: SubParsers) -> None:
    p = subparsers.add_parser(
        "plant", help="print the default plant file (the simulated robot's physics) or check one",
        description="The plant file: one TOML file for everything physical the simulation assumes (robot, "
                    "drive motor, brake servo, encoder). --default prints today's values, every field "
                    "commented with unit and range; --check FILE validates one and lists what it changes.")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--default", action="store_true", help="print the default plant file on stdout")
    what.add_argument("--check", metavar="FILE", help="validate the plant file FILE")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``robbit plant``: exit 0 (printed, or the file is valid), 2 (the file refused)."""
    from hil.robot import default_plant
    from robbit.commands.next_step import say
    from sim_plant.plant_file import PlantFileError, format_plant, load_plant

    default = default_plant()
    if args.default:  # stdout: the file alone (robbit plant --default > plant.toml)
        sys.stdout.write(format_plant(default, HEADER))
        sys.stdout.flush()
        say(["plant", "--check", "plant.toml"], stream=sys.stderr,
            before="save it (robbit plant --default > plant.toml), change what differs on your robot",
            why="then robbit hil --plant plant.toml")
        return EXIT_OK
    try:
        plant = load_plant(args.check, default)
    except PlantFileError as e:
        print("robbit plant: %s" % e, file=sys.stderr)
        return EXIT_USAGE
    changed = plant.differences(default)
    print("%s: a valid plant file; %s" % (args.check, "the same as the default" if not changed
                                           else "differs from the default in %d field%s:"
                                           % (len(changed), "" if len(changed) == 1 else "s")))
    for line in changed:
        print("  " + line)
    say(["hil", "--plant", args.check], why="the HIL robot built from it")
    return EXIT_OK


def plant_scenario(sc: Scenario, path: str | None, command: str) -> Scenario | None:
    """``sc`` on the robot of the plant file ``path`` (None: ``sc`` itself); None after
    the one-line error (``robbit COMMAND: ...``) when the file is refused."""
    if path is None:
        return sc
    from hil.robot import scenario_with_plant_file
    from sim_plant.plant_file import PlantFileError

    try:
        return scenario_with_plant_file(sc, path)
    except PlantFileError as e:
        print("robbit %s: --plant: %s" % (command, e), file=sys.stderr)
        return None


def simulate_plant(path: str | None, model: str) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """For the plant file ``path`` in ``model``: (the keyword arguments of
    ``analysis.reduced.simulate.simulate``, what the result records of the plant);
    ({}, {}) without one. The full model takes the file's robot, the reduced model its
    masses, inertias and disc (it has no friction); neither has a drive or a servo.
    None after the one-line error when the file is refused."""
    if path is None:
        return {}, {}
    from hil.robot import default_plant
    from sim_plant.plant_file import PlantFileError, load_plant

    try:
        plant = load_plant(path, default_plant())
    except PlantFileError as e:
        print("robbit simulate: --plant: %s" % e, file=sys.stderr)
        return None
    return plant_model_kwargs(plant, model), {"plant": plant.as_dict(), "plant_file": path}


def sweep_robot(path: str | None) -> dict[str, Any] | None:
    """``run_performance``'s keywords for the plant file ``path``: its robot ({} without
    one); None after the one-line error when the file is refused."""
    if path is None:
        return {}
    from hil.robot import default_plant
    from sim_plant.plant_file import PlantFileError, load_plant

    try:
        return {"robot": load_plant(path, default_plant()).as_dict()["robot"]}
    except PlantFileError as e:
        print("robbit sweep: --plant: %s" % e, file=sys.stderr)
        return None


def plant_model_kwargs(plant: PlantFile, model: str) -> dict[str, Any]:
    """``simulate``'s keywords for ``plant`` in ``model`` (reduced or full)."""
    params = plant.robot_params()
    if model == "full":
        return {"params": params}
    from analysis.reduced.params import Params
    from analysis.reduced.shapes import OffsetDisc

    return {"params": Params(m_S_kg=params.m_S_kg, m_R_kg=params.m_R_kg, I_S_kgm2=params.I_S_kgm2,
                             I_R_kgm2=params.I_R_kgm2, g_m_per_s2=params.g_m_s2),
            "shape": OffsetDisc(params.R_m, params.a_m)}
