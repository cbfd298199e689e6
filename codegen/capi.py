"""The C API as one table, and the generated data layouts.

``api(designs)`` lists every public function of the generated library (name,
arguments with C types, return type, one documentation line).  The same
table renders the header's prototypes (``templates/header.h.j2``), the API
reference (``templates/api.md.j2``) and, through the model card, the
runtime's ctypes declarations: a prototype is written once.

``STATE_FIELDS`` is the controller struct's state (the runtime views it) and
``op_layout`` the cache of everything that depends on alpha only; the
template renders both from here, so no offset is kept in step by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

#: C spelling of the table's types; ``{p}`` is the plant prefix.
C_TYPES = {"real": "ncsgs_real", "real*": "ncsgs_real *", "ctrl*": "{p}_ctrl *",
           "unsigned": "unsigned", "int": "int", "size_t": "size_t", "node*": "{p}_node *",
           "const node*": "const {p}_node *", "link*": "{p}_link *", "const link*": "const {p}_link *",
           "frame*": "{p}_frame *", "const frame*": "const {p}_frame *",
           "bytes": "const uint8_t *", "frame_out": "uint8_t *", "uint32": "uint32_t",
           "uint64": "uint64_t", "uint64*": "uint64_t *", "uint32*": "uint32_t *", "counts": "uint32_t *",
           "sim_run*": "{p}_sim_run *"}


@dataclass(frozen=True)
class Arg:
    """One argument: ``type`` is a key of ``C_TYPES`` or ``real[n]`` (an output array)."""

    type: str
    name: str

    def c(self, prefix: str) -> str:
        if self.type.startswith("real["):
            return f"ncsgs_real {self.name}{self.type[4:]}"
        t = C_TYPES[self.type].format(p=prefix)
        return f"{t}{self.name}" if t.endswith("*") else f"{t} {self.name}"


@dataclass(frozen=True)
class Function:
    """One public C function (without the ``ncsgs_<plant>_`` prefix)."""

    name: str
    args: tuple
    ret: str
    doc: str
    group: str = "controller"      # "design": pure design functions; "controller": per-sample

    def prototype(self, prefix: str, width: int = 110) -> str:
        """``int ncsgs_p_name(...);`` wrapped at ``width`` with aligned continuation lines."""
        head = f"{self.ret} {prefix}_{self.name}("
        parts = [a.c(prefix) for a in self.args] or ["void"]
        lines, line = [], head
        for i, part in enumerate(parts):
            piece = part + (", " if i < len(parts) - 1 else ");")
            if len(line) + len(piece.rstrip()) > width and line.strip() != head.strip():
                lines.append(line.rstrip())
                line = " " * len(head)
            line += piece
        lines.append(line)
        return "\n".join(lines)

    @property
    def told(self) -> tuple:
        """A step function's arguments about the network, between (c, y, r) and (flags, u)."""
        names = [a.name for a in self.args]
        return tuple(n for n in names[3:] if n not in ("flags", "u")) \
            if self.name.startswith("step_") else ()

    def card(self) -> dict:
        return {"name": self.name, "ret": self.ret, "doc": self.doc, "group": self.group,
                "args": [[a.type, a.name] for a in self.args]}


def _real(*names):
    return tuple(Arg("real", n) for n in names)


def api(designs) -> list:
    """The public functions for ``designs`` (registry order), grouped as in the header."""
    fns = [Function("zoh", (*_real("alpha"), Arg("real[4]", "Phi"), Arg("real[2]", "Gamma")), "int",
                    "Phi = e^(A T) (row-major) and Gamma = int_0^T e^(A s) ds B at alpha.", "design"),
           Function("delay_input", (*_real("alpha", "tau"), Arg("real[2]", "Gd0"), Arg("real[2]", "Gd1")),
                    "int", "Gd0 = int_0^(T-tau) e^(A s) ds B and Gd1 = int_(T-tau)^T e^(A s) ds B.",
                    "design")]
    for d in designs:
        gain = Arg(f"real[{d.nk}]", "K" if d.continuous else "L")
        fns.append(Function(f"gains_{d.name}", (*_real(*d.gain_args), gain, Arg(f"real[{d.nh}]", "H")),
                            "int", f"State-feedback and observer gains of the {d.name} design.",
                            "design"))
    fns += [Function("ctrl_size", (), "size_t", "sizeof the controller struct (for bindings)."),
            Function("init", (Arg("ctrl*", "c"), *_real("y0", "r0")), "int",
                     "Put the controller at the equilibrium of alpha = clamp(r0), consistent with y0.")]
    step = [d for d in designs if d.has_step]
    for d in step:
        fns.append(Function(f"step_{d.name}", (Arg("ctrl*", "c"), *_real("y", "r", *d.step_args),
                                               Arg("real*", "u")),
                            "int", f"One sample of the {d.name} controller: the command u for y(kT) and r."))
    for d in step:
        flags = ("NO_MEASUREMENT", "COMMAND_LOST", *d.step_flags)
        fns.append(Function(f"step_{d.name}_ex", (Arg("ctrl*", "c"), *_real("y", "r", *d.step_args),
                                                 Arg("unsigned", "flags"), Arg("real*", "u")),
                            "int", f"step_{d.name} with fault flags ("
                                   + ", ".join(f"NCSGS_{f}" for f in flags) + ")."))
    fns.append(Function("command_lost", (Arg("ctrl*", "c"),), "int",
                        "The last command never reached the actuator: correct the observer."))
    return fns + NODE_API + SIM_API


#: The two ends of the wire (``ncsgs_<p>_node.h``): the node at the plant, the controller's link,
#: the frame codec.  ``key`` is 16 bytes; NULL only with the UNAUTHENTICATED option.
NODE_API = [
    Function("node_size", (), "size_t", "sizeof the node struct (for bindings).", "node"),
    Function("node_init", (Arg("node*", "n"), Arg("int", "design"), Arg("bytes", "key"),
                           Arg("real", "u0"), Arg("uint32", "safe_after"),
                           Arg("unsigned", "options")), "int",
             "Start the node of a design (NODE_<NAME>) applying u0; safe_after samples without "
             "a valid command engage the safe command (0: never).", "node"),
    Function("node_sample", (Arg("node*", "n"), Arg("uint64", "t_us"), Arg("real", "y"),
                             Arg("frame_out", "frame")), "int",
             "Take the sample y at t_us (applying every command due by then): its frame, with "
             "the acknowledgement of the newest command applied.", "node"),
    Function("node_receive", (Arg("node*", "n"), Arg("bytes", "data"), Arg("size_t", "len"),
                              Arg("uint64", "t_us")), "int",
             "A datagram arrived at t_us: accept its command (applied on arrival, or due at "
             "t_k + buffer T; NCSGS_UNCERTIFIED: with a delay beyond the design's certified "
             "range, counted) or refuse it with the reason (counted); commands due by t_us "
             "are applied first.", "node"),
    Function("node_command", (Arg("node*", "n"), Arg("uint64", "t_us"), Arg("real*", "u")), "int",
             "The command in force at t_us, applying every accepted command due by then "
             "(NCSGS_SAFE: the safe command).", "node"),
    Function("node_due", (Arg("const node*", "n"), Arg("uint64*", "t_us")), "int",
             "1 and the instant the next buffered command is due, or 0: none.", "node"),
    Function("node_applied", (Arg("const node*", "n"), Arg("uint32*", "seq"),
                              Arg("uint32*", "delay_us")), "int",
             "1 and the sequence number and delay of the command in force, or 0: u0 or the "
             "safe command.", "node"),
    Function("node_uncertified", (Arg("const node*", "n"), Arg("uint32*", "count")), "int",
             "The commands accepted with a delay beyond the range the design is certified on "
             "(each returned NCSGS_UNCERTIFIED from node_receive).", "node"),
    Function("node_rejected", (Arg("const node*", "n"), Arg("counts", "counts")), "int",
             "The refused frames by reason (counts[NCSGS_FRAME_REASONS], in the order of "
             "the E_FRAME_ codes from -10 down).", "node"),
    Function("link_size", (), "size_t", "sizeof the link struct (for bindings).", "link"),
    Function("link_init", (Arg("link*", "l"), Arg("bytes", "key"), Arg("unsigned", "options")),
             "int", "Start the controller's end of the wire.", "link"),
    Function("link_receive", (Arg("link*", "l"), Arg("bytes", "data"), Arg("size_t", "len"),
                              Arg("frame*", "sample")), "int",
             "A datagram arrived: the sample frame in it, newer than every one accepted, or "
             "the reason it is refused (counted).", "link"),
    Function("link_command", (Arg("const link*", "l"), Arg("const frame*", "sample"),
                              Arg("real", "u"), Arg("frame_out", "frame")), "int",
             "The command frame answering sample with u.", "link"),
    Function("link_rejected", (Arg("const link*", "l"), Arg("counts", "counts")), "int",
             "The refused frames by reason, as node_rejected.", "link"),
]


#: The compiled closed loop (``ncsgs_<p>_sim.h``; host only): the nonlinear plant, the node
#: and the controller of one design, run after run.
SIM_API = [
    Function("sim", (Arg("sim_run*", "runs"), Arg("size_t", "count")), "int",
             "Run count closed loops (each sim_run: its inputs, the caller's output arrays); "
             "NCSGS_OK, or the first run's error (its result and error_k say where).", "sim"),
]

#: One run of ``sim`` (``{p}_sim_run``), in order: (name, type, meaning).  The type is a key of
#: ``SIM_TYPES``; arrays have one element per sample (n) unless said.  The runtime builds its
#: ctypes structure from this table through the model card.
SIM_FIELDS = (
    ("design", "int", "NODE_<NAME>: the design's controller and node"),
    ("flags", "unsigned", "flags every step takes (NCSGS_UNSHAPED: r as a step)"),
    ("n", "int32", "samples"),
    ("substeps", "int32", "RK4 steps per sampling period (scaled to each hold interval)"),
    ("buffer", "uint32", "the node's buffer [samples] (the design's, or a replay's 0)"),
    ("safe_after", "uint32", "the node's safe_after (0: never)"),
    ("deadline_us", "uint64", "the node's deadline [us]"),
    ("x0", "double[2]", "the plant's initial state (x1, x2)"),
    ("u0", "double", "the command in force before the first is applied"),
    ("param", "const double*", "the plant's parameters, in SIM_PARAMETERS order"),
    ("r", "const double*", "the reference"),
    ("noise", "const double*", "added to y(kT) before it is sampled"),
    ("glitch", "const double*", "added to the sample the controller gets"),
    ("delay", "const double*", "each command's delay [s] (not finite: lost)"),
    ("told", "const double*", "the delay a design told tau_k is told"),
    ("told_error", "const double*", "added to the acknowledged delay a design is told"),
    ("sensor_lost", "const uint8*", "1: the controller steps without the sample"),
    ("ack_lost", "const uint8*", "1: the acknowledgement of command k is lost"),
    ("lost", "const uint8*", "1: the controller is told command k-1 never arrived"),
    ("y", "double*", "out: y(kT) with its noise"),
    ("u", "double*", "out: the command"),
    ("applied", "double*", "out: the delay each command was applied with [s] (NaN: never)"),
    ("status", "int32*", "out: the step's status"),
    ("on_stop", "uint8*", "out: 1 when the plant rests on a stop at (k+1)T"),
    ("safe", "uint8*", "out: 1 while the node holds its safe command at kT"),
    ("result", "int32", "out: NCSGS_OK or the error that ended the run"),
    ("error_k", "int32", "out: the sample of that error (-1: none)"),
)

#: C spelling of the ``SIM_FIELDS`` types
SIM_TYPES = {"int": "int", "unsigned": "unsigned", "int32": "int32_t", "uint32": "uint32_t",
             "uint64": "uint64_t", "double": "double", "double[2]": "double",
             "const double*": "const double *", "const uint8*": "const uint8_t *",
             "double*": "double *", "int32*": "int32_t *", "uint8*": "uint8_t *"}


def sim_fields() -> list:
    """``SIM_FIELDS`` as (C declaration, meaning) for the template."""
    out = []
    for name, t, doc in SIM_FIELDS:
        ctype = SIM_TYPES[t]
        decl = f"{ctype}{name}" if ctype.endswith("*") else f"{ctype} {name}"
        out.append((decl + ("[2]" if t == "double[2]" else "") + ";", doc))
    return out


#: The controller struct's state, in order (all ncsgs_real): (name, count, comment).
STATE_FIELDS = (
    ("dev", 3, "observer: x1^, x2^, u^(k-1) minus the plan's x1, x2, u_p(k-1) (robust: the prediction before tau_prev)"),
    ("w", 1, "integral action [{u}]"),
    ("alpha", 1, "operating point of the last call"),
    ("x1ss", 1, "x1_ss(alpha)"),
    ("uss", 1, "u_ss(alpha)"),
    ("g0", 2, "Gd0 of the last step (no-delay designs: Gamma; buffered: 0)"),
    ("u_last", 1, "the last command sent"),
    ("u_held", 1, "the command in force before it"),
    ("la", 1, "La of the last step: w = -La x_a is rescaled when La changes at a fixed alpha"),
    ("rejects", 1, "samples in a row without an accepted one: rejected by the gate or missing (a count)"),
    ("envelope", 1, "envelope of the accepted innovations |e| (decays by GATE_DECAY a step)"),
    ("plan", 2, "the reference plan at the last sample (the tv behind a hold: d - 1 samples on): x1, x2"),
    ("plan_u", 1, "the plan's last command u_p(k-1) (the feed-forward) [{u}]"),
    ("plan_held", 1, "the plan's command before it, u_p(k-2)"),
    ("plan_tau", 1, "the delay the plan's last command lands with (robust: told at the next step)"),
    ("tau_last", 1, "tv: the delay it was told at the last step, that of u(k-1), which its current estimator completes the prediction with (other designs: 0)"),
    ("plan_rest", 1, "1 while the plan rests at the equilibrium of alpha (nothing to integrate), else 0"),
    ("uncertified", 1, "steps told a delay outside the design's certified range (NCSGS_UNCERTIFIED; a count)"),
)


#: The struct's fields of a spec with d > 1 (``DesignSpec.delay_max``), d - 1 each, oldest
#: first: arrays even for one entry (the step loops over them); absent for d = 1.
QUEUE_FIELDS = (
    ("queue", "the NDC's buffer of d samples: the commands sent and not in force yet, oldest "
              "first: u(k-d+1) ... u(k-1), in force from the next sample on (u_last: the one "
              "due now)"),
    ("plan_queue", "the plan's commands of the same samples"),
    ("ahead", "the tv's hold of d - 1 samples: x1^ minus the plan's x1 predicted for kT ... "
              "(k+d-2)T (dev: (k+d-1)T)"),
    ("plan_ahead", "the plan's x1 at the same instants (plan: at (k+d-1)T)"),
)


def state_fields(queue: int) -> tuple:
    """``STATE_FIELDS`` and, for a buffer of ``queue`` + 1 samples, ``QUEUE_FIELDS``."""
    return STATE_FIELDS + tuple((n, queue, doc) for n, doc in QUEUE_FIELDS if queue)


def op_layout(n_tau_cache: int) -> list:
    """The alpha-only cache ``ctrl.op``: [(NAME, offset, size, comment)] and its length.

    ``n_tau_cache`` slots at the end hold the alpha-only parts of the
    tau-scheduled gain kernels.
    """
    parts = (("A1", 1, ""), ("A2", 1, ""), ("B2", 1, ""), ("C1", 1, ""), ("X1SS", 1, ""),
             ("USS", 1, ""), ("LAM", 1, "lambda = a1/2"), ("Q", 1, "q = psi^2 = lambda^2 - a2"),
             ("R", 1, "sqrt(|q|)"), ("ET", 1, "e^(-lambda T)"), ("PHI", 4, "Phi(T)"),
             ("GAM", 2, "Gamma(T)"), ("K", 4, "gains of the alpha-only designs: L1, L2, Ld, La"),
             ("H", 3, "observer gain of every design: H1, H2, Hd"),
             ("F", 2, "the reference plan's virtual gain at the hold T"),
             ("A", n_tau_cache, "alpha-only parts of the tau-scheduled gains (kernels, tables)"))
    out, off = [], 0
    for name, size, comment in parts:
        out.append((name, off, size, comment))
        off += size
    return out, off
