"""When a run's injected faults start and end: all of them at ``at_us`` from the run's
start, and all cleared together once each is transient and the longest has lasted its
duration. One schedule serves the lock-step rig and the board-firmware harness."""


class FaultSchedule:
    """``step(rig, t_rel_us)`` once per control tick, before the loop ticks; afterwards
    ``injected_us`` (None until the injection) and ``stopped`` (cleared) say where it is."""

    def __init__(self, running, at_us):
        self.running = running
        self.at_us = at_us
        self.injected_us = None
        self.stopped = False

    def step(self, rig, t_rel_us):
        running = self.running
        if running and self.injected_us is None and t_rel_us >= self.at_us:
            self.injected_us = t_rel_us
            for f in running:
                f.active = True
                f.rig = rig
                f.start(rig)
                rig.rec.event(t_rel_us * 1e-6, "inject", fault=f.name)
        if self.injected_us is not None and not self.stopped:
            for f in running:
                if hasattr(f, "tick"):
                    f.tick(rig)
            if all(f.transient for f in running) and t_rel_us >= self.injected_us + max(
                    f.duration_s for f in running) * 1e6:
                self.stopped = True
                for f in running:
                    f.active = False
                    f.stop(rig)
                    rig.rec.event(t_rel_us * 1e-6, "clear", fault=f.name)

    def report(self, rig, first_fault, safe_us, recovered):
        """One row per running fault into ``rig.fault_report``: ``first_fault`` is
        (t_rel_us, name) of the first detection or None, ``safe_us`` when the safe state
        was reached (None: never), ``recovered`` whether the run hopped on after the reset."""
        injected_us = self.injected_us
        for f in self.running:
            row = {"fault": f.name, "expect": f.expect, "injected_s": None if injected_us is None
                   else round(injected_us * 1e-6, 6), "bound_ms": round(f.bound_s(rig) * 1e3, 1)}
            if first_fault is not None:
                row.update(detected=first_fault[1], detection_ms=round((first_fault[0] - injected_us) * 1e-3, 1))
            else:
                row.update(detected=None, detection_ms=None)
            row["safe_ms"] = None if safe_us is None else round((safe_us - injected_us) * 1e-3, 1)
            row["recovered"] = recovered
            rig.fault_report.append(row)
