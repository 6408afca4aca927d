"""The script text both YADE decks share, written once.

reference/yade/deck.py (spheres and clumps) and reference/yade/levelset.py (level-set bodies)
each write their own set-up (imports, materials, bodies, the drum) and then the same engines,
frame writer and run protocol, filled in here with what differs:

* :data:`ENGINES`: the plane walls, ``O.engines`` (collider, contact geometry functors, the
  Hertz-Mindlin law of reference.mapping), the ``RotationEngine`` that turns the drum from the
  start of rotation, ``O.dt`` and ``quaternion(body)``. Fields: ``bounds`` (the Bo1 functors),
  ``collider_options``, ``geometries`` (the Ig2 functors), ``turned`` (the script's list of
  turned body ids) and ``turned_note`` (its comment). :func:`engines` gives the same text
  with another law's Ip2 and Law2 functors (:data:`LAW_FUNCTORS`; ``ENGINES`` is
  ``engines("hertz-mindlin")``).
* :data:`FRAME_WRITER`: ``write_frame(handle, step)``, one frame in the format
  reference.dumps.read_yade reads. Fields: ``body`` (the YADE body id of lsdem's particle k)
  and ``pose`` (lines that turn YADE's pose into lsdem's; empty where they are the same:
  deck.py fills in its clumps').
  Contacts go through ``OWNER`` (YADE body id -> lsdem particle) and ``WALL_ID``.
* :data:`PROTOCOL`: dumps/frames.txt, the end of settling (by time or by kinetic energy,
  ``kinetic_energy()`` per particle as lsdem measures it), the start of rotation (writes
  dumps/start.txt, turns ``TURN`` at ``OMEGA``), the end of the run and the progress lines
  reference.engines reads. Field: ``banner`` (the line printed before the first step).

Each is a :class:`string.Template` (the scripts use no ``$`` of their own); :func:`script_text`
puts a deck's header, its mapped constants and the body together.

:data:`LAW_FUNCTORS` names, per lsdem law (``[material] law``), the YADE material class and
the Ip2/Law2 functors a deck writes (reference.mapping says why each matches):

* ``"hertz-mindlin"``: ``FrictMat`` with ``Ip2_FrictMat_FrictMat_MindlinPhys`` (betan, betas,
  eta, krot from the script's BETAN, BETAS, ETA, KROT) and ``Law2_ScGeom_MindlinPhys_Mindlin``;
* ``"linear"``: ``ViscElMat`` with its stiffnesses and dashpots given per material (kn, ks,
  cn, cs), ``Ip2_ViscElMat_ViscElMat_ViscElPhys()`` and ``Law2_ScGeom_ViscElPhys_Basic()``.
"""

from string import Template

from ..errors import ReferenceError


def script_text(header, constants, body):
    """A whole script: the ``header`` comment lines, then the mapped values (``constants``, a dict,
    one ``NAME = repr(value)`` a line, which the body reads as globals) and the ``body``
    (a deck's set-up followed by these pieces)."""
    lines = list(header) + ["", "# ---- the mapped values (reference/mapping.py) ----"]
    lines += [f"{key} = {value!r}" for key, value in constants.items()]
    return "\n".join(lines + ["", body]) + "\n"


LAW_FUNCTORS = {
    "hertz-mindlin": {"material": "FrictMat", "physics_class": "Ip2_FrictMat_FrictMat_MindlinPhys",
                      "law_class": "Law2_ScGeom_MindlinPhys_Mindlin",
                      "physics": "Ip2_FrictMat_FrictMat_MindlinPhys(betan=BETAN, betas=BETAS, eta=ETA, krot=KROT)",
                      "law": "Law2_ScGeom_MindlinPhys_Mindlin(includeMoment=ETA > 0)"},
    "linear": {"material": "ViscElMat", "physics_class": "Ip2_ViscElMat_ViscElMat_ViscElPhys",
               "law_class": "Law2_ScGeom_ViscElPhys_Basic",
               "physics": "Ip2_ViscElMat_ViscElMat_ViscElPhys()", "law": "Law2_ScGeom_ViscElPhys_Basic()"},
}
"""Per lsdem law: the YADE material class, the Ip2 and Law2 class names (for imports) and the
functors as written in ``O.engines``."""


def law_functors(law):
    """LAW_FUNCTORS[law], or ReferenceError naming the laws a YADE deck writes."""
    try:
        return LAW_FUNCTORS[law]
    except KeyError:
        raise ReferenceError(f"[material] law = {law!r}: the YADE decks write "
                             + " | ".join(f'"{name}"' for name in LAW_FUNCTORS)) from None


_ENGINES = Template(r'''for k, (axis, offset, sense) in enumerate(PLANES):
    WALL_ID[O.bodies.append(utils.wall(offset, axis, sense=sense, material=wall_mat))] = -10 - k

O.engines = [
    ForceResetter(),
    InsertionSortCollider([$bounds]$collider_options),
    InteractionLoop(
        [$geometries],
        [$physics],
        [$law],
    ),
    NewtonIntegrator(damping=0.0, gravity=tuple(GRAVITY)),
]
TURN = None
if $turned:  # $turned_note
    TURN = RotationEngine(ids=$turned, rotationAxis=(0, 0, 1), rotateAroundZero=True, zeroPoint=(0, 0, 0),
                          angularVelocity=0.0)
    O.engines = O.engines[:-1] + [TURN] + O.engines[-1:]
O.dt = DT


def quaternion(body):
    axis, angle = body.state.ori.toAxisAngle()
    s = math.sin(0.5 * angle)
    return (math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s)
''')


def engines(law):
    """ENGINES with the Ip2 and Law2 functors of lsdem's ``law`` (LAW_FUNCTORS); the other
    fields are left for the deck to fill in."""
    functors = law_functors(law)
    return Template(_ENGINES.safe_substitute(physics=functors["physics"], law=functors["law"]))


ENGINES = engines("hertz-mindlin")

FRAME_WRITER = Template(r'''def write_frame(handle, step):
    rows = []
    for k in range(N):
        st = O.bodies[$body].state
        p, v, w = st.pos, st.vel, st.angVel
        q = quaternion(O.bodies[$body])
$pose        rows.append("P %d %.12e %.12e %.12e %.15e %.15e %.15e %.15e %.12e %.12e %.12e %.12e %.12e %.12e"
                    % (k, p[0], p[1], p[2], q[0], q[1], q[2], q[3], v[0], v[1], v[2], w[0], w[1], w[2]))
    contacts = []
    for inter in O.interactions:
        if not inter.isReal:
            continue
        a, b = inter.id1, inter.id2
        force = inter.phys.normalForce  # F_n times the normal from a to b; the force on a is -normalForce
        n = inter.geom.normal
        magnitude = force.norm()
        if a in OWNER and b in OWNER:
            contacts.append((OWNER[a], OWNER[b], magnitude, -n[0], -n[1], -n[2]))
        elif a in OWNER:
            contacts.append((OWNER[a], WALL_ID.get(b, -1), magnitude, -n[0], -n[1], -n[2]))
        elif b in OWNER:
            contacts.append((OWNER[b], WALL_ID.get(a, -1), magnitude, n[0], n[1], n[2]))
    handle.write("FRAME %d %.12e %d %d\n" % (step, step * DT, N, len(contacts)))
    handle.write("\n".join(rows) + "\n")
    if contacts:
        handle.write("\n".join("C %d %d %.10e %.10e %.10e %.10e" % c for c in contacts) + "\n")
    handle.write("END %d\n" % step)
    handle.flush()
''')

PROTOCOL = Template(r'''frames = open(FRAMES, "w")
frames.write(MAGIC + "\n")
total = SETTLE_STEPS + ROTATION_STEPS
RUN = {"rotating": False, "start": None, "end": total, "clock": time.time(), "began": time.time()}


def start_rotation(step):
    with open(START, "w") as start:
        start.write(MAGIC + "\n")
        write_frame(start, step)
    if TURN is not None:
        TURN.angularVelocity = OMEGA
    RUN.update(rotating=True, start=step, end=step + ROTATION_STEPS)


def hook():
    """After every step (the last engine): frames, the start of rotation, the end of the run.
    The state seen here is that after O.iter + 1 steps."""
    step = O.iter + 1
    frame = step % FRAME_EVERY == 0
    if frame:
        write_frame(frames, step)
        now = time.time()
        if now - RUN["clock"] > 2.0:
            RUN["clock"] = now
            rate = step / max(now - RUN["began"], 1e-9)
            print("yade: step %d/%d  t = %.4f s  %s  %.0f steps/s  %.3g particle-steps/s"
                  % (step, RUN["end"], step * DT, "turning" if RUN["rotating"] else "settling", rate, rate * N),
                  flush=True)
    if not RUN["rotating"]:
        if SETTLE_MODE == "energy":
            # lsdem: the first frame with kinetic energy per particle below SETTLE_ENERGY, or past SETTLE_STEPS
            if frame and (step >= SETTLE_STEPS or kinetic_energy() < SETTLE_ENERGY):
                start_rotation(step)
        elif step >= SETTLE_STEPS:
            start_rotation(step)
    if step >= RUN["end"] and RUN["rotating"]:
        O.pause()


O.engines = O.engines + [PyRunner(iterPeriod=1, initRun=True, command="hook()")]
$banner
write_frame(frames, 0)
if SETTLE_STEPS == 0 and SETTLE_MODE == "time":
    start_rotation(0)
if not (RUN["rotating"] and ROTATION_STEPS == 0):
    O.run()
    O.wait()
frames.close()
began = RUN["began"]
elapsed = time.time() - began
print("yade: done, %d steps in %.3f s (%.3g particle-steps/s)" % (RUN["end"], elapsed, RUN["end"] * N / max(elapsed, 1e-9)),
      flush=True)
''')
