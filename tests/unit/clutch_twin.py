"""A brute-force twin of the clutch search (issue 15, item 5), built another way on purpose.

splitsearch.design.clutch works in exact rationals, merges members by union-find and applies
Rule 5 by pruning a graph of shafts and PGs. This twin works in floats: shafts by breadth-first
search over an adjacency list, speeds as an SVD null space, ranks by numpy's ``matrix_rank``,
and couplings from the *torques* instead of a graph: the internal forces F allowed by the
free-rolling shafts (dᵀF = 0, Rule 5) give each main shaft a torque row (plus one rigid
coupling column per pair of shafts on one member set, as codes._kinematic does for MG2 "out"),
and shafts are coupled when they lie on a common circuit of those rows (matroid components).
It re-derives placements and the screen from the issue text. Only the step definitions are
shared; no splitsearch code is called beyond reading design codes.
"""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np

SHAFTS = ("engine", "output", "MG1", "MG2")
TOL = 1e-9


def members(n_pgs):
    return [f"{n}{j + 1}" for j in range(n_pgs) for n in "SCR"] + list(SHAFTS) + ["G"]


def parse(code):
    tokens = code.split()
    out = tokens[3].lower() == "out"
    rows = tokens[:3] + ([] if out else [tokens[3]])
    return rows, out


def grounded_nodes(code):
    rows, _ = parse(code)
    return [f"{n}{j + 1}" for j in range(len(rows[0])) for n in "CRS" if all(r[j] != n for r in rows)]


def placements(code):
    """A brake on each grounded node, optionally one clutch from it to a shaft; <= 2 clutches."""
    out = []
    for g in grounded_nodes(code):
        out.append(((g, "G"),))
        out.extend(((g, "G"), (g, s)) for s in SHAFTS)
    return [p for p in out if len(p) <= 2] if len(grounded_nodes(code)) == 1 else []


def components(names, edges):
    adjacent = {m: [] for m in names}
    for a, b in edges:
        adjacent[a].append(b)
        adjacent[b].append(a)
    label, n = {}, 0
    for start in names:
        if start in label:
            continue
        queue = deque([start])
        label[start] = n
        while queue:
            m = queue.popleft()
            for x in adjacent[m]:
                if x not in label:
                    label[x] = n
                    queue.append(x)
        n += 1
    return label


def null(A, n):
    if A.shape[0] == 0:
        return np.eye(n)
    u, s, vt = np.linalg.svd(A)
    r = int((s > TOL * max(1.0, s.max() if s.size else 1.0)).sum())
    return vt[r:].T


def rnk(vectors):
    vectors = [v for v in vectors]
    return 0 if not vectors else int(np.linalg.matrix_rank(np.array(vectors, dtype=float), tol=1e-8))


def mode_structure(code, clutches, engaged, ks):
    rows, out = parse(code)
    n_pgs = len(rows[0])
    names = members(n_pgs)
    clutched = {m for c in clutches for m in c}
    edges = []
    for j in range(n_pgs):
        for n in "CRS":
            node = f"{n}{j + 1}"
            on = [s for s, r in zip(SHAFTS, rows) if r[j] == n]
            if on:
                edges.append((node, on[0]))
            elif node not in clutched:
                edges.append((node, "G"))
    if out:
        edges.append(("MG2", "output"))
    edges += list(engaged)
    label = components(names, edges)
    ground = label["G"]
    comps = sorted({label[m] for m in names} - {ground})
    col = {c: i for i, c in enumerate(comps)}
    A = np.zeros((n_pgs, len(comps)))
    for j in range(n_pgs):
        k = float(ks[j])
        for n, coef in (("C", k + 1), ("R", -k), ("S", -1.0)):
            c = label[f"{n}{j + 1}"]
            if c != ground:
                A[j, col[c]] += coef
    V = null(A, len(comps))
    speed = {m: (np.zeros(V.shape[1]) if label[m] == ground else V[col[label[m]]]) for m in names}
    # torques: forces allowed by the free-rolling member sets (Rule 5), then the main shafts' rows
    free = [c for c in comps if not any(label[s] == c for s in SHAFTS)]
    Z = null(np.array([A[:, col[c]] for c in free]).reshape(len(free), n_pgs), n_pgs)
    torque = {s: (np.zeros(Z.shape[1]) if label[s] == ground else A[:, col[label[s]]] @ Z) for s in SHAFTS}
    rigid = [(a, b) for a, b in itertools.combinations(SHAFTS, 2) if label[a] == label[b] != ground]
    for i, (a, b) in enumerate(rigid):
        for s in SHAFTS:
            torque[s] = np.append(torque[s], 1.0 if s == a else (-1.0 if s == b else 0.0))
    return speed, torque


def blocks(torque):
    """Matroid components of the shafts' torque rows (a zero row is alone)."""
    live = [s for s in SHAFTS if np.abs(torque[s]).max(initial=0) > TOL]
    parent = {s: s for s in SHAFTS}
    for size in range(2, len(live) + 1):
        for subset in itertools.combinations(live, size):
            if rnk([torque[s] for s in subset]) == size - 1 and all(
                rnk([torque[s] for s in subset if s != x]) == size - 1 for x in subset
            ):
                root = parent[subset[0]]
                for s in subset:
                    old = parent[s]
                    for t in SHAFTS:
                        if parent[t] == old:
                            parent[t] = root
    return parent


def is_zero(v):
    return np.abs(v).max(initial=0) < TOL


def classify(code, clutches, engaged, ks):
    speed, torque = mode_structure(code, clutches, engaged, ks)
    E, O, M1, M2 = (speed[s] for s in SHAFTS)
    if is_zero(O):
        return {"cls": "locked"}
    drive = [v for v in (E, M1, M2) if not is_zero(v)]
    if rnk(drive + [O]) > rnk(drive):
        return {"cls": "neutral"}
    block = blocks(torque)
    in_out = [s for s in SHAFTS if block[s] == block["output"] and not is_zero(speed[s])]
    if rnk([speed[s] for s in in_out]) > 2:
        return {"cls": "neutral"}
    mgs = sum(m in in_out for m in ("MG1", "MG2"))
    if "engine" not in in_out:
        if is_zero(E):
            return {"cls": "ev", "mgs": mgs}
        if any(block[m] == block["engine"] and not is_zero(speed[m]) for m in ("MG1", "MG2")):
            return {"cls": "series", "mgs": mgs}
        return {"cls": "ev", "mgs": mgs}
    if rnk([E, O]) == 1:
        return {"cls": "fixed_gear", "ratio": float(E @ O / (O @ O)), "mgs": mgs}
    basis = np.array([E, O]).T
    N = []
    for m in ("MG1", "MG2"):
        coeffs = np.linalg.lstsq(basis, speed[m], rcond=None)[0] if m in in_out else np.zeros(2)
        N.append(coeffs)
    mps = [None if abs(a) < TOL else -b / a for a, b in N]
    if mgs < 2:
        return {"cls": "one_mg_split", "mps": mps, "mgs": mgs}
    levers = [None if abs(a + b) < TOL else a / (a + b) for a, b in N]
    at0 = [v is not None and abs(v) < TOL for v in levers]
    at1 = [v is not None and abs(v - 1) < TOL for v in levers]
    if sum(a or b for a, b in zip(at0, at1)) == 2:
        cls = "series"
    elif any(at0):
        cls = "input_split"
    elif any(at1):
        cls = "output_split"
    else:
        cls = "compound_split"
    return {"cls": cls, "mps": mps, "mgs": mgs}


def synchronous(code, clutches, before, after, ks, engine_runs):
    speed, _ = mode_structure(code, clutches, tuple(set(before) | set(after)), ks)
    if is_zero(speed["output"]):
        return False
    return not (engine_runs and is_zero(speed["engine"]))


def within(v, low, high):
    return v is not None and low - TOL <= v <= high + TOL


def screen(code, clutches, ks, launch=(1.5, 4.0), cruise=(0.5, 1.0)):
    states = [s for n in range(len(clutches) + 1) for s in itertools.combinations(clutches, n)]
    modes = [classify(code, clutches, s, ks) for s in states]
    L = [i for i, m in enumerate(modes) if (m["cls"] == "input_split" and any(within(v, *launch) for v in m["mps"] if v is not None))
         or (m["cls"] == "ev" and m["mgs"] >= 1)]
    C = [i for i, m in enumerate(modes) if (m["cls"] in ("input_split", "compound_split", "output_split") and any(within(v, *cruise) for v in m["mps"] if v is not None))
         or (m["cls"] == "fixed_gear" and within(m["ratio"], *cruise))]
    shift = any(i != j and synchronous(code, clutches, states[i], states[j], ks, "ev" not in (modes[i]["cls"], modes[j]["cls"])) for i in L for j in C)
    return [m["cls"] for m in modes], bool(L), bool(L) and bool(C), bool(L) and bool(C) and shift


def counts(codes, ks):
    """Clutched designs at each step (in, launch, cruise, shift), in all and per placement kind."""
    total = {"in": 0, "launch": 0, "cruise": 0, "shift": 0}
    per: dict[str, dict] = {}
    for code in codes:
        for p in placements(code):
            kind = "brake" + "".join(f"+{b}" for a, b in p if b != "G")
            _, launch, cruise, shift = screen(code, p, ks)
            for bucket in (total, per.setdefault(kind, {"in": 0, "launch": 0, "cruise": 0, "shift": 0})):
                bucket["in"] += 1
                bucket["launch"] += launch
                bucket["cruise"] += cruise
                bucket["shift"] += shift
    return {"steps": total, "by_placement": dict(sorted(per.items()))}
