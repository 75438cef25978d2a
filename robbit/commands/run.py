"""``robbit run``: drive the real robot from a lab configuration (TOML).

Order: validate the configuration -> open the ports -> pre-flight checks (no torque) ->
explicit arm (type ``arm``, or ``--yes``) -> real-time run with a live status line ->
safe state and flushed recording, whatever ends the run.
"""

import math
import sys
import time

from firmware.config import ConfigError


def add_parsers(sub):
    p = sub.add_parser("run", help="run the real robot (EPOS2 over CAN, Arduino brake over serial)")
    p.add_argument("--config", required=True, metavar="LAB.toml", help="lab configuration (see host/lab_config.py)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="override run.duration_s [s]")
    p.add_argument("--folder", default=None, metavar="DIR", help="recording folder (default: a new one under run.record)")
    p.add_argument("--yes", action="store_true", help="arm without asking (scripts, HIL)")
    p.add_argument("--skip-brake-test", action="store_true", help="pre-flight without the engage/release test")
    p.add_argument("--no-display", action="store_true", help="no live status line")
    p.add_argument("--allow-unsupervised-drive", action="store_true",
                   help="arm although drive.master_heartbeat_ms = 0 (the drive would not notice a dead PC; logged)")
    p.set_defaults(func=run)


def model_speed_estimate(cfg, duration_s=10.0):
    """Converged speed [m/s] the full model predicts for this control (the robot has no
    sensor of its own position: the display shows this model figure beside the hop rate)."""
    import numpy as np

    from sim_plant.physics import simulate_batch

    r = simulate_batch(np.array([cfg.flywheel_torque_Nm]), np.array([cfg.impulse_limit_Nms]), duration_s=duration_s,
                       pause_s=cfg.flight_pause_ms * 1e-3, resume="pause")
    v = float(r["mean_speed_m_per_s"][0])
    return v if np.isfinite(v) else None


class StatusLine:
    """Live terminal display: state, flywheel speed, impulse per hop, hop rate, and the
    model's speed estimate for the control."""

    def __init__(self, cfg, hz, stream=sys.stderr, speed_estimate_m_per_s=None):
        self.cfg = cfg
        self.speed_estimate = speed_estimate_m_per_s
        self.every_s = 1.0 / hz if hz > 0 else None
        self.next_s = 0.0
        self.stream = stream
        self.hop_times = []
        self.last_brake = 0
        self.last_impulse = 0

    def __call__(self, t_s, rec):
        from firmware.states import state_name

        if rec.brake and not self.last_brake:
            self.hop_times.append(t_s)
            self.last_impulse = rec.impulse_uNms
        self.last_brake = rec.brake
        if self.every_s is None or t_s < self.next_s:
            return
        self.next_s = t_s + self.every_s
        w = rec.velocity_rpm * 2 * math.pi / 60.0 / self.cfg.gear_ratio
        recent = [t for t in self.hop_times if t > t_s - 3.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 else 0.0
        speed = "-" if self.speed_estimate is None else "%.2f m/s (model)" % self.speed_estimate
        self.stream.write("\r t %6.2f s  %-6s  flywheel %6.1f rad/s  impulse/hop %.4f Nms  hops %3d  %.2f Hz  "
                          "speed %s " % (t_s, state_name(rec.state), w, self.last_impulse * 1e-6,
                                         len(self.hop_times), rate, speed))
        self.stream.flush()


def run(args):
    from host.recording import new_run_folder
    from host.lab import LabSession, PreflightError
    from host.lab_config import load_lab_config

    try:
        lab = load_lab_config(args.config)
    except ConfigError as e:
        print("robbit run: %s" % e, file=sys.stderr)
        return 2
    duration = args.duration if args.duration is not None else lab.run["duration_s"]
    if not 0 < duration <= 3600:
        print("robbit run: --duration must be in (0, 3600] s, got %s s" % duration, file=sys.stderr)
        return 2
    # before any device is opened: once the drive is commissioned its link must never pause
    speed_estimate = None if args.no_display else model_speed_estimate(lab.control)
    folder = args.folder or new_run_folder(lab.run["record"], "lab")
    session = LabSession(lab, folder, allow_unsupervised=args.allow_unsupervised_drive)
    try:
        try:
            session.open()
        except Exception as e:
            print("robbit run: cannot open the devices: %s" % e, file=sys.stderr)
            return 3
        try:
            report = session.preflight(test_brake=not args.skip_brake_test)
        except PreflightError as e:
            print("robbit run: pre-flight failed:", file=sys.stderr)
            for name, ok, detail in e.report:
                print("  [%s] %s (%s)" % ("ok" if ok else "FAILED", name, detail), file=sys.stderr)
            return 4
        for name, ok, detail in report:
            print("  [ok] %s (%s)" % (name, detail), file=sys.stderr)
        if not args.yes:
            with session.keep_alive():  # the drive's heartbeat consumer must keep hearing us
                try:
                    answer = input("Type 'arm' to apply motor torque T = %.3f Nm: " % lab.control.motor_torque_Nm)
                except EOFError:
                    answer = ""
            if answer.strip().lower() != "arm":
                print("robbit run: not armed; nothing was driven", file=sys.stderr)
                return 5
        display = None
        if not args.no_display:
            display = StatusLine(lab.control, lab.run["display_hz"], speed_estimate_m_per_s=speed_estimate)
        wall0 = time.monotonic()
        timing = session.run(duration, on_tick=display)
        if display is not None:
            sys.stderr.write("\n")
        print("recording: %s" % folder)
        print("hops: %d, faults: %s, ran %.2f s; period error p50 %s us, p99 %s us" % (
            timing["hops"], ", ".join(f["fault"] for f in timing["faults"]) or "none", time.monotonic() - wall0,
            timing.get("period_error_p50_us"), timing.get("period_error_p99_us")))
        return 0
    finally:
        session.close()
