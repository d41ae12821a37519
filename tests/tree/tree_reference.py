#!/usr/bin/env python3
"""A second, independent implementation of the tree metrics of docs/METRICS.md ("Assembly
trees"), standard library only, for tests/tree/tree_cli_test.cpp to check the C++ scorer
against, item by item.

usage: tree_reference.py MAIN_DATA_JSON TREES_DIR CLASSES_JSON
  TREES_DIR      <Category>/<name>/tree.json per item (a JSON string holding the list, or the list)
  CLASSES_JSON   rar-eval trees --format json output: its "classes" give each item's class_of
Prints {"published": {item: {metric: value}}, "flat": ..., "chain": ...} as JSON.
"""
import itertools
import json
import math
import os
import sys

ENUMERATE_LIMIT = 100000


def collapse(t):
    if isinstance(t, list):
        if len(t) == 1:
            return collapse(t[0])
        return [collapse(c) for c in t]
    return t


def leaves(t):
    if isinstance(t, list):
        out = []
        for c in t:
            out += leaves(c)
        return out
    return [t]


def has_empty(t):
    return isinstance(t, list) and (len(t) == 0 or any(has_empty(c) for c in t))


def valid(t, n):
    return sorted(leaves(t)) == list(range(n)) and not has_empty(t)


def canon(t, label=None):
    if isinstance(t, list):
        if len(t) == 1:
            return canon(t[0], label)
        return "(" + ",".join(sorted(canon(c, label) for c in t)) + ")"
    if label is None:
        return str(t)
    return str(label[t]) if 0 <= t < len(label) else "!" + str(t)


def inner_nodes(t):
    """Every inner node of t (t itself first), as lists."""
    if not isinstance(t, list):
        return []
    out = [t]
    for c in t:
        out += inner_nodes(c)
    return out


def subassembly_sets(t):
    c = collapse(t)
    nodes = inner_nodes(c)
    return set(tuple(sorted(leaves(x))) for x in nodes[1:])


def prf(mp, np_, mt, nt):
    p = mp / np_ if np_ else 0.0
    r = mt / nt if nt else 0.0
    return p, r, (2 * p * r / (p + r) if p + r > 0 else 0.0)


def sub_f1(pred_sets, true_sets, is_valid):
    if not pred_sets and not true_sets:
        return 1.0 if is_valid else 0.0
    inter = len(pred_sets & true_sets)
    return prf(inter, len(pred_sets), inter, len(true_sets))[2]


def sub_f1_max(pred, truth, class_of, is_valid):
    true_sets = subassembly_sets(truth)
    pred_sets = subassembly_sets(pred)
    if not pred_sets and not true_sets:
        return 1.0 if is_valid else 0.0
    n = len(class_of)
    groups = {}
    for i, c in enumerate(class_of):
        groups.setdefault(c, []).append(i)
    groups = [g for g in groups.values() if len(g) > 1]
    count = 1
    for g in groups:
        count *= math.factorial(len(g))
    if count > ENUMERATE_LIMIT:
        return None
    best = 0.0
    for perms in itertools.product(*[itertools.permutations(g) for g in groups]):
        sigma = list(range(n))
        for g, p in zip(groups, perms):
            for a, b in zip(g, p):
                sigma[a] = b
        moved = set(tuple(sorted(sigma[i] if 0 <= i < n else i for i in s)) for s in pred_sets)
        best = max(best, sub_f1(moved, true_sets, is_valid))
    return best


def paths(t):
    """part id -> list of root paths (tuples of inner-node ids)."""
    out = {}
    counter = itertools.count()

    def walk(x, path):
        if isinstance(x, list):
            me = next(counter)
            for c in x:
                walk(c, path + (me,))
        else:
            out.setdefault(x, []).append(path)

    walk(collapse(t), ())
    return out


def lca_depth(a, b):
    k = 0
    while k < len(a) and k < len(b) and a[k] == b[k]:
        k += 1
    return k


def topology(pa, pb, pc):
    ab, ac, bc = lca_depth(pa, pb), lca_depth(pa, pc), lca_depth(pb, pc)
    if ab > ac and ab > bc:
        return "ab"
    if ac > ab and ac > bc:
        return "ac"
    if bc > ab and bc > ac:
        return "bc"
    return "none"


def triplets(pred, truth, n):
    if n < 3:
        return 1.0 if valid(pred, n) else 0.0
    pp, tp = paths(pred), paths(truth)
    agree = total = 0
    for a, b, c in itertools.combinations(range(n), 3):
        total += 1
        if any(len(pp.get(x, [])) != 1 for x in (a, b, c)):
            continue
        agree += topology(pp[a][0], pp[b][0], pp[c][0]) == topology(tp[a][0], tp[b][0], tp[c][0])
    return agree / total


def children_set(pred, truth):
    def sigs(t):
        out = []
        for x in inner_nodes(collapse(t)):
            parts = tuple(sorted(leaves(x)))
            kids = tuple(sorted(tuple(sorted(leaves(c))) for c in x if isinstance(c, list)))
            out.append((parts, kids))
        return out

    p, t = sigs(pred), sigs(truth)
    ps, ts = set(p), set(t)
    return prf(sum(s in ts for s in p), len(p), sum(s in ps for s in t), len(t))


def score(pred, truth, n, class_of):
    keys = ["valid", "exact", "exact_classes", "subassembly_f1", "subassembly_f1_classes",
            "triplets", "children_set_precision", "children_set_recall", "children_set_f1"]
    if pred is None:
        return {k: 0.0 for k in keys}
    ok = valid(pred, n)
    cs = children_set(pred, truth)
    return {
        "valid": float(ok),
        "exact": float(ok and canon(pred) == canon(truth)),
        "exact_classes": float(ok and canon(pred, class_of) == canon(truth, class_of)),
        "subassembly_f1": sub_f1(subassembly_sets(pred), subassembly_sets(truth), ok),
        "subassembly_f1_classes": sub_f1_max(pred, truth, class_of, ok),
        "triplets": triplets(pred, truth, n),
        "children_set_precision": cs[0],
        "children_set_recall": cs[1],
        "children_set_f1": cs[2],
    }


def main():
    data = json.load(open(sys.argv[1]))
    tree_dir = sys.argv[2]
    classes = json.load(open(sys.argv[3]))["classes"]
    out = {"published": {}, "flat": {}, "chain": {}}
    for item in data:
        key = item["category"] + "/" + item["name"]
        if key not in classes:  # not among the items rar-eval scored
            continue
        n = item["parts_ct"]
        truth = item["assembly_tree"]
        class_of = classes[key]["class_of"]
        f = os.path.join(tree_dir, item["category"], item["name"], "tree.json")
        pred = None
        if os.path.exists(f):
            pred = json.load(open(f))
            if isinstance(pred, str):
                pred = json.loads(pred)
        out["published"][key] = score(pred, truth, n, class_of)
        out["flat"][key] = score(list(range(n)), truth, n, class_of)
        chain = [0, 1] if n >= 2 else list(range(n))
        for i in range(2, n):
            chain = [chain, i]
        out["chain"][key] = score(chain, truth, n, class_of)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
