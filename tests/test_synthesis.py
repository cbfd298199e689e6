"""The switched synthesis' SDPs: the early feasibility answer and the slack-free LMIs."""

import numpy as np
import pytest

from ncsgs.symbolic import designs
from ncsgs.synthesis import store, switched
from ncsgs.synthesis.problem import problem
from ncsgs.synthesis.sdp import SDP, T, bmat


def _box(lo, hi):
    sdp = SDP()
    P = sdp.symmetric(3)
    sdp.lmi(lambda x: P(x) - lo * np.eye(3), [P])
    sdp.lmi(lambda x: hi * np.eye(3) - P(x), [P])
    return sdp


def test_feasible_stops_at_a_strictly_feasible_point_and_agrees_with_solve():
    ok = _box(1.0, 5.0)
    assert ok.feasible() and ok.status == "Feasible"      # stopped early, the point checked
    sdp = SDP()                                           # the point itself: inside the box
    P = sdp.symmetric(3)
    sdp.lmi(lambda x: P(x) - np.eye(3), [P])
    sdp.lmi(lambda x: 5.0 * np.eye(3) - P(x), [P])
    eig = np.linalg.eigvalsh(P(sdp.point()))
    assert 1.0 < eig[0] and eig[-1] < 5.0 and sdp.status == "Feasible"
    assert _box(6.0, 5.0).point() is None
    assert _box(1.0, 5.0).solve() is not None
    bad = _box(6.0, 5.0)
    assert not bad.feasible() and bad.status != "Feasible"
    assert _box(6.0, 5.0).solve() is None
    # P = I is the only point: Clarabel solves it to the end, on the boundary, not strictly
    flat = _box(1.0, 1.0)
    assert flat.point() is not None and flat.status == "Solved"
    assert not _box(1.0, 1.0).feasible()


def _with_slack(cells, rho, groups):
    """Daafouz & Bernussou's LMIs with the slack G_i (the form the synthesis dropped)."""
    n, N = 4, len(cells)
    sdp = SDP()
    Qs = [sdp.symmetric(n) for _ in range(groups)]
    Q = [Qs[i * groups // N] for i in range(N)]
    G = [sdp.matrix(n, n) for _ in range(N)]
    Y = [sdp.matrix(1, n) for _ in range(N)]
    for q in Qs:
        sdp.lmi(lambda x, q=q: q(x) - np.eye(n), [q])
        sdp.lmi(lambda x, q=q: switched.KAPPA * np.eye(n) - q(x), [q])
    for i in range(N):
        for A, B in cells[i]:
            for q in Qs:
                def F(x, i=i, q=q, A=A, B=B):
                    Gi = G[i](x)
                    AG = A @ Gi - B[:, None] * Y[i](x)
                    return bmat([[rho * rho * (Gi + T(Gi) - Q[i](x)), T(AG)], [AG, q(x)]])
                sdp.lmi(F, [Q[i], G[i], Y[i]] + ([] if q is Q[i] else [q]))
    return sdp


@pytest.mark.parametrize("node_index", [0, 20], ids=lambda i: f"node{i}")
def test_the_slack_matrices_add_nothing_at_the_tables_fastest_decay(ce152_model, node_index):
    """Both forms are feasible at the committed table's fastest decay and infeasible one
    bisection step faster: dropping G_i lost nothing."""
    tv = next(d for d in designs.REGISTRY if d.name == "tv")
    synthesis = tv.synthesis(ce152_model.spec)
    prob = problem(ce152_model, synthesis)
    best = store.tables(ce152_model, synthesis)["rho_best"][node_index]
    node = prob.nodes[node_index]
    W = switched.coordinates(node, prob.digits)
    Wi = np.linalg.inv(W)
    cells = [[(switched.rounded(W @ A @ Wi, prob.digits), switched.rounded(W @ B, prob.digits))
              for A, B in cell]
             for cell in switched.cell_vertices(node, prob.T, np.asarray(prob.edges))]
    for rho, expected in ((best, True), (best - switched.RHO_TOL, False)):
        plain = switched._lmis(cells, rho, False, prob.lyapunov_cells)[0].feasible()
        slack = _with_slack(cells, rho, prob.lyapunov_cells).solve() is not None
        assert plain == slack == expected, (rho, plain, slack)


def test_a_range_without_gains_names_the_widest_run_that_has_them(ce152_model, monkeypatch):
    """generate's syntheses fail with the alphas that have no gains and the widest run of
    neighbouring nodes that do (the range to narrow the plant's alpha_range to)."""
    prob = problem(ce152_model, designs.COMMON)
    alphas = [n.alpha for n in prob.nodes]
    missing = {0, 7, 19, 20}                       # node 0, one inside, the top two
    monkeypatch.setattr(store, "solve_run", lambda job: [
        None if alphas.index(n.alpha) in missing else {"L": [[0.0] * 4], "rho": 0.9,
                                                       "rho_best": 0.89} for n in job[1]])
    with pytest.raises(store.CertifyError) as info:
        store.solve(prob, workers=1)
    said = str(info.value)
    assert f"certified at alpha = {alphas[0]:g}, {alphas[7]:g}, {alphas[19]:g}, {alphas[20]:g} " \
           "for delays in [0 T, 0.5 T]" in said, said
    assert said.endswith(f"on alpha in [{alphas[8]:g}, {alphas[18]:g}] (narrow the plant's "
                         "alpha_range to it)"), said
    assert store.widest_run(alphas[:3], [False] * 3) is None


def test_loop_gains_stabilise_a_switched_loop_through_the_states_they_read():
    """synthesis.loop_gains: an unstable state x (x+ = 1.2 x + 0.1 e + b u) driven by an
    estimator error e (e+ = 0.5 e) that the gain does not read; two cells of b.  The gains
    read x only, every cell's loop decays at the rate searched for, and the LMIs say no
    below the error's own 0.5."""
    from ncsgs.errors import NcsgsValueError
    from ncsgs.synthesis import loop_gains

    def A():
        return np.array([[0.5, 0.0], [0.1, 1.2]])
    cells = [[(A(), np.array([0.0, 1.0]))], [(A(), np.array([0.0, 0.8])),
                                             (A(), np.array([0.0, 0.9]))]]
    g = loop_gains.synthesise(cells, [1], floor=0.3)
    assert g is not None and g.L.shape == (2, 1) and 0.5 <= g.rho_best < 0.55, g
    for cell, Li in zip(cells, g.L):
        for Av, b in cell:
            M = Av - np.outer(b, [0.0, Li[0]])
            assert np.max(np.abs(np.linalg.eigvals(M))) <= g.rho + 1e-9
    assert not loop_gains.lmis(cells, [1], 0.45)[0].feasible()
    # a second plant (family 1: it never switches to the first) whose input is half as
    # strong: with a Lyapunov function of its own, the first plant held to 0.6 while the
    # second's rate is searched
    both = [c + [(A(), b * 0.5, 1) for _, b in c] for c in cells]
    h = loop_gains.synthesise(both, [1], floor=0.3, rates={0: 0.6})
    assert h is not None and h.rho_best >= 0.5, h
    for cell, Li in zip(both, h.L):
        for v in cell:
            r = 0.6 if len(v) == 2 else h.rho
            M = v[0] - np.outer(v[1], [0.0, Li[0]])
            assert np.max(np.abs(np.linalg.eigvals(M))) <= r + 1e-9
    with pytest.raises(NcsgsValueError, match="rates must give"):
        loop_gains.lmis(both, [1], 0.9, rates={2: 0.5})
    with pytest.raises(NcsgsValueError, match="reads must be"):
        loop_gains.lmis(cells, [2], 0.9)
    with pytest.raises(NcsgsValueError, match="groups must divide"):
        loop_gains.lmis(cells, [1], 0.9, groups=3)
    with pytest.raises(NcsgsValueError, match="scale must be"):
        loop_gains.lmis(cells, [1], 0.9, scale=[1.0, -1.0])
    with pytest.raises(NcsgsValueError, match="floor must be"):
        loop_gains.synthesise(cells, [1], floor=1.0)
