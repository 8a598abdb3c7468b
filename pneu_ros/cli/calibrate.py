"""``pneu calibrate``: fit the pneumatic calibration to recorded inflation curves."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "calibrate", help="fit orifice conductance, critical ratio, dead volume, supply pressure and valve "
                          "dead time to inflation curves",
        description="Each CSV is one inflation with the valve held open: header time_s,pressure_pa, time in s "
                    "from the valve command, gauge pressure in Pa.")
    p.add_argument("csv", nargs="+", help="inflation curves (time_s,pressure_pa)")
    p.add_argument("-o", "--output", required=True, help="calibration YAML to write, e.g. config/calibration.yaml")
    p.add_argument("--volume-curve", default=None,
                   help="chamber V(p) as CSV pressure_pa,volume_m3 (default: the stand-in curve of hardware.yaml)")
    p.add_argument("--process", choices=("isothermal", "adiabatic"), default="isothermal",
                   help="gas process in the chamber")
    p.add_argument("--config", default=None, help="hardware YAML (default: config/hardware.yaml)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import io

    import numpy as np

    from ..actuate.calibration import fit_calibration, read_inflation_csv
    from ..actuate.hardware import load_calibration, load_hardware_config, write_calibration
    from ..actuate.model import VolumeCurve
    from ..atomic import check_creatable
    from ..config import read_text_bounded
    from ..errors import InputError

    check_creatable(args.output)
    cfg = load_hardware_config(args.config)
    curves = [read_inflation_csv(path) for path in args.csv]
    if args.volume_curve:
        text = read_text_bounded(args.volume_curve)
        if not any(line.strip() for line in text.splitlines()[1:]):
            raise InputError(f"{args.volume_curve}: no rows of pressure_pa,volume_m3 after the header")
        try:
            data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
        except ValueError as exc:
            raise InputError(f"{args.volume_curve}: cannot read pressure_pa,volume_m3 ({exc})") from None
        if data.shape[1] != 2:
            raise InputError(f"{args.volume_curve}: expected rows of two numbers pressure_pa,volume_m3, got "
                             f"{data.shape[1]} column(s)")
        try:
            volume = VolumeCurve(data[:, 0], data[:, 1])
        except InputError as exc:
            raise InputError(f"{args.volume_curve}: {exc}") from None
    else:
        volume = cfg.chamber.curve()
    initial = dataclasses.replace(load_calibration(), process=args.process)
    fit = fit_calibration(curves, volume, initial)
    write_calibration(args.output, fit.params, fit={**fit.report(), "curves": [c.source for c in curves]})
    prm = fit.params
    print(f"sonic_conductance {prm.sonic_conductance:.4g} m^3/(s Pa)  "
          f"critical_pressure_ratio {prm.critical_pressure_ratio:.3f}  "
          f"dead_volume {prm.dead_volume * 1e6:.3f} cm^3  supply_pressure {prm.supply_pressure:.0f} Pa  "
          f"valve_dead_time {prm.valve_dead_time * 1e3:.2f} ms")
    print(f"rms {fit.rms_pa:.1f} Pa, max {fit.max_abs_pa:.1f} Pa over {fit.n_points} samples -> {args.output}")
    return 0
