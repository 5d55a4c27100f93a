"""The stepping kernel: one block of fixed macro steps as generated straight-line Python.

:class:`~cosim.engine.master.Master` binds, for each component, the raw ctypes functions
(``fmi2SetReal``, ``fmi2DoStep``, ``fmi2GetReal``), preallocated value-reference and
value arrays, and which value columns feed which inputs (a plain copy or
``sum(gain * src + offset)``). :func:`compile_block` turns that into the source of one
function, with every component's calls written out in stepping order and every
array, function and column index bound as a local (no attribute lookups, no inner
loops over inputs), and ``exec``-s it once per run. For a 4-FMU, 1 ms scenario this
takes the master's own share of a step from about a third of the bare FMI call cost
to a few percent.

The generated function ``block(k, nb, t0, h, rows, vals_np)`` performs macro steps
``k .. k+nb-1`` (``t = t0 + k h``; Gauss-Seidel: each component's inputs from the
latest outputs, then doStep, then its outputs; Jacobi: all inputs from the outputs at
``t_k`` first, then all doSteps, then all outputs) and copies the value vector into
``rows[b]`` after each step. It returns ``(done, None)`` or, on an FMI status above
warning, ``(done, (component, call, status, k))`` with ``done`` the steps completed.

Multi-rate (``experiment.step_multiples``): a component with multiple ``m > 1`` is
written inside ``if k % m == 0:`` and steps ``m h``; with all multiples 1 the generated
source is exactly the single-rate one.
"""
from __future__ import annotations


def _inputs(i: int, it) -> list[str]:
    """Lines that fill component ``i``'s input buffer from the value vector ``v``."""
    lines = [f"ib{i}[{j}] = v[{col}]" for j, col in it.ident]
    for j, ss in it.linear:
        terms = " + ".join(f"v[{col}] * {g!r} + {o!r}" for col, g, o in ss)
        lines.append(f"ib{i}[{j}] = {terms}")
    return lines


def _call(i: int, what: str, args: str, call: str, ind: str) -> list[str]:
    return [f"{ind}st = {what}{i}({args})",
            f"{ind}if st > 1:",
            f"{ind}    return b, (names[{i}], {call!r}, st, k)"]


def source(insts, jacobi: bool, mult=None) -> str:
    """Source of the block function for ``insts`` (master ``_Inst`` records) in stepping order.

    ``mult`` (multi-rate, ``experiment.step_multiples``): per component its step multiple
    ``m``; a component with ``m > 1`` is due only at macro steps ``k`` with ``k % m == 0``
    and then steps ``m h`` (its inputs sampled, its outputs held in between). With all
    multiples 1 (or ``mult`` None) the source is the single-rate one, unchanged.
    """
    ind = "        "
    mult = [1] * len(insts) if mult is None else [int(m) for m in mult]
    body = [f"{ind}t = t0 + k * h"]
    if any(m > 1 for m in mult):
        body += [f"{ind}H{i} = h * {m}" for i, m in enumerate(mult) if m > 1]
    hstep = lambda i: "h" if mult[i] == 1 else f"H{i}"  # noqa: E731
    set_ = lambda i, it, ind: _call(i, "sr", f"c{i}, iv{i}, {it.n_in}, ib{i}", "fmi2SetReal", ind)  # noqa: E731
    do = lambda i, it, ind: _call(i, "ds", f"c{i}, t, {hstep(i)}, 1", "fmi2DoStep", ind)  # noqa: E731
    get = lambda i, it, ind: _call(i, "gr", f"c{i}, ov{i}, {it.n_out}, op{i}", "fmi2GetReal", ind)  # noqa: E731

    def due(i, lines_of):
        """Component ``i``'s lines, guarded by ``k % m == 0`` when it is decimated."""
        if mult[i] == 1:
            return lines_of(ind)
        inner = lines_of(ind + "    ")
        return [f"{ind}if k % {mult[i]} == 0:"] + inner if inner else []

    if jacobi:
        for i, it in enumerate(insts):
            body += due(i, lambda ind_, i=i, it=it: [ind_ + ln for ln in _inputs(i, it)])
        for i, it in enumerate(insts):
            body += due(i, lambda ind_, i=i, it=it: (set_(i, it, ind_) if it.n_in else []) + do(i, it, ind_))
        for i, it in enumerate(insts):
            body += due(i, lambda ind_, i=i, it=it: get(i, it, ind_) if it.n_out else [])
    else:
        for i, it in enumerate(insts):
            body += due(i, lambda ind_, i=i, it=it: ([ind_ + ln for ln in _inputs(i, it)] + set_(i, it, ind_)
                                                     if it.n_in else [])
                        + do(i, it, ind_) + (get(i, it, ind_) if it.n_out else []))
    body += [f"{ind}rows[b] = vals_np", f"{ind}k += 1"]
    head = ["def block(k, nb, t0, h, rows, vals_np):", "    for b in range(nb):"]
    return "\n".join(head + body + ["    return nb, None", ""])


def compile_block(insts, vals, jacobi: bool, mult=None):
    """The block function for ``insts`` reading and writing the ctypes value vector ``vals``.

    ``mult``: per component its step multiple (multi-rate), see :func:`source`."""
    env: dict = {"v": vals, "names": [it.name for it in insts]}
    for i, it in enumerate(insts):
        env.update({f"c{i}": it.c, f"sr{i}": it.set_real, f"ds{i}": it.do_step, f"gr{i}": it.get_real,
                    f"iv{i}": it.in_vrs, f"ib{i}": it.in_buf, f"ov{i}": it.out_vrs, f"op{i}": it.out_ptr})
    code = compile(source(insts, jacobi, mult), "<cosim.engine.kernel>", "exec")
    exec(code, env)
    return env["block"]
