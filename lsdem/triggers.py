"""Output scheduling: the steps that get a frame, a checkpoint or the drum's start (HOOMD-style triggers).

A trigger answers two questions about a step number, as HOOMD-blue's
``Trigger`` does the first: does it fire at this step (``trigger(step)``),
and at which step after this one must the loop stop for it
(``trigger.next_stop(step)``, None for none). ``lsdem.run.Run`` advances the
numba time loop straight to the nearest stop, so no Python runs between two
scheduled operations.

The schedule of a case at time step dt (``Schedule``):

    frames       Periodic(frame_every), and the run's last step: a frame in
                 trajectory.h5 and ParaView, and its thermo row
    checkpoints  Periodic(checkpoint_every); Never for checkpoint_interval = 0
                 (the loop also writes one at the end and on a signal)
    drum start   settle_mode = "time": From(settle_steps), the drum turns after
                 ``settle`` seconds. settle_mode = "energy": decided at each
                 frame step (``Schedule.settled``): the drum turns at the first
                 frame where the kinetic energy per particle is below
                 ``settle_energy`` (J), and after ``settle`` seconds at the latest.
                 Species are assigned when the drum starts: 0 (blue) for centres
                 at x < 0, 1 (red) otherwise, as in the paper.
"""


class Trigger:
    """Fires at some step numbers; ``next_stop`` says where the loop must stop for it."""

    def __call__(self, step):
        raise NotImplementedError

    def next_stop(self, step):
        """The first step after ``step`` at which the loop must stop for this trigger (None: none)."""
        raise NotImplementedError


class Periodic(Trigger):
    """Fires at every multiple of ``period`` (HOOMD-blue's Periodic with phase 0)."""

    def __init__(self, period):
        if period < 1:
            raise ValueError(f"a period of {period} steps: expected at least 1")
        self.period = period

    def __call__(self, step):
        return step % self.period == 0

    def next_stop(self, step):
        return (step // self.period + 1) * self.period

    def __repr__(self):
        return f"Periodic({self.period})"


class From(Trigger):
    """Fires at every step from ``start`` on. What it starts happens once, so the loop stops at
    ``start`` only: ``next_stop`` is None once ``start`` is reached."""

    def __init__(self, start):
        self.start = start

    def __call__(self, step):
        return step >= self.start

    def next_stop(self, step):
        return self.start if self.start > step else None

    def __repr__(self):
        return f"From({self.start})"


class Never(Trigger):
    """Fires at no step."""

    def __call__(self, step):
        return False

    def next_stop(self, step):
        return None

    def __repr__(self):
        return "Never()"


class Schedule:
    """Step numbers and triggers of the scheduled operations of a case at time step ``dt``."""

    def __init__(self, case, dt):
        self.dt = dt
        self.settle_steps = int(round(case.time.settle / dt))
        self.rotation_steps = int(round(case.time.duration / dt))
        self.frame_every = max(1, int(round(case.output.frame_interval / dt)))
        interval = case.output.checkpoint_interval
        self.checkpoint_every = max(1, int(round(interval / dt))) if interval > 0 else 0
        self.energy_mode = case.time.settle_mode == "energy"
        self.settle_energy = case.time.settle_energy
        self.frames = Periodic(self.frame_every)
        self.checkpoints = Periodic(self.checkpoint_every) if self.checkpoint_every else Never()

    def total_steps(self, rotation_start):
        return rotation_start + self.rotation_steps

    def drum_start(self, rotation_start, rotating):
        """The trigger of the drum's start: From(rotation_start) while that step is known (settle_mode
        "time", or a resumed run) and the drum is not yet turning; Never otherwise."""
        return From(rotation_start) if rotation_start is not None and not rotating else Never()

    def next_stop(self, step, end, drum_start):
        """The nearest step after ``step`` at which the loop must stop: the run's last step ``end``,
        a frame, a checkpoint or the drum's start (the trigger ``drum_start``)."""
        stops = (end, self.frames.next_stop(step), self.checkpoints.next_stop(step), drum_start.next_stop(step))
        return min(stop for stop in stops if stop is not None)

    def frame_due(self, step, end):
        """Whether ``step`` gets a frame and a thermo row: a multiple of frame_every, or the last step ``end``."""
        return self.frames(step) or step == end

    def settled(self, step, kinetic_energy_per_particle):
        """settle_mode = "energy", at a frame step: whether the drum starts turning now (the bed
        is below settle_energy, or the settle time is over)."""
        return kinetic_energy_per_particle < self.settle_energy or step >= self.settle_steps
