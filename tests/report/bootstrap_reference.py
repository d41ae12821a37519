#!/usr/bin/env python3
"""An independent implementation of the report's statistics (src/report/bootstrap.cpp), from
their definitions in docs/METRICS.md, for tests/report/bootstrap_test.cpp to compare with.

Standard library only. The definitions:

- the random stream is splitmix64 seeded with `seed` (Vigna's reference: the outputs for
  seed 1234567 begin 6457827717110365317, 3203168211198807973, checked by --self-test);
  a uniform index in [0, n) is (next * n) >> 64;
- bootstrap_mean: `resamples` times, n indices drawn in order, the mean of the values they
  name (summed left to right, then divided by n); the means sorted; the interval is the
  alpha/2 and 1 - alpha/2 quantiles (alpha = 1 - level), linear interpolation between
  order statistics (R's type 7); fewer than 2 values or no resample: the mean, three times;
- paired_test: d_i = a_i - b_i; the difference's interval is bootstrap_mean(d) with the
  same seed; the sign flips come from the stream seeded with seed ^ 0x5851f42d4c957f2d, one
  64-bit draw per 64 items, bit j (lowest first) set keeping d_j's sign and clear flipping
  it; a flipped mean counts as extreme when |mean| >= |observed mean| - 1e-12 (1 + |observed
  mean|); p = (1 + extreme) / (1 + resamples).

Python floats are IEEE doubles, and every sum is taken in the C++ code's order, so the
results are equal to the last bit, not merely close.

Usage: bootstrap_reference.py '{"case": "bootstrap", "values": [...], "resamples": R,
"seed": S, "level": L}', '{"case": "paired", "a": [...], "b": [...], ...}',
'{"case": "two_level", "values": [[...], ...], ...}' or '{"case": "samples", "items":
[{"truth": [[i, j], ...], "samples": [[[i, j], ...] or null, ...]}, ...], ...}', or a list of
such objects; prints one JSON object (a list for a list; floats as repr, which round-trips).
--self-test checks the splitmix64 vector.
"""
import json
import math
import sys

MASK = (1 << 64) - 1
PERMUTATION_STREAM = 0x5851F42D4C957F2D


class SplitMix64:
    def __init__(self, seed):
        self.state = seed & MASK

    def next(self):
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return z ^ (z >> 31)

    def below(self, n):
        return (self.next() * n) >> 64


def mean(v):
    total = 0.0
    for x in v:
        total += x
    return total / len(v) if v else 0.0


def quantile(sorted_values, q):
    if not sorted_values:
        return 0.0
    pos = q * (len(sorted_values) - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (pos - lo) * (sorted_values[hi] - sorted_values[lo])


def bootstrap_mean(values, resamples, seed, level):
    m = mean(values)
    out = {"estimate": m, "low": m, "high": m, "indices": [], "means": []}
    if len(values) < 2 or resamples < 1:
        return out
    rng = SplitMix64(seed)
    n = len(values)
    means = []
    for _ in range(resamples):
        total = 0.0
        idx = []
        for _ in range(n):
            i = rng.below(n)
            idx.append(i)
            total += values[i]
        out["indices"].append(idx)
        means.append(total / n)
    out["means"] = list(means)
    means.sort()
    alpha = 1.0 - level
    out["low"] = quantile(means, alpha / 2)
    out["high"] = quantile(means, 1 - alpha / 2)
    return out


def paired_test(a, b, resamples, seed, level):
    diff = [x - y for x, y in zip(a, b)]
    interval = bootstrap_mean(diff, resamples, seed, level)
    observed = abs(mean(diff))
    tolerance = 1e-12 * (1.0 + observed)
    rng = SplitMix64(seed ^ PERMUTATION_STREAM)
    extreme = 0
    n = len(diff)
    for _ in range(resamples):
        total = 0.0
        for i in range(0, n, 64):
            bits = rng.next()
            for j in range(i, min(n, i + 64)):
                total += diff[j] if bits & 1 else -diff[j]
                bits >>= 1
        if abs(total / max(1, n)) >= observed - tolerance:
            extreme += 1
    return {
        "items": n,
        "mean_a": mean(a),
        "mean_b": mean(b),
        "difference": {k: interval[k] for k in ("estimate", "low", "high")},
        "extreme": extreme,
        "p_value": (1.0 + extreme) / (1.0 + resamples),
    }


def bootstrap_two_level(values, resamples, seed, level):
    m = mean([mean(v) for v in values])
    out = {"estimate": m, "low": m, "high": m}
    if len(values) < 2 or resamples < 1:
        return out
    rng = SplitMix64(seed)
    n = len(values)
    means = []
    for _ in range(resamples):
        total = 0.0
        for _ in range(n):
            v = values[rng.below(n)]
            if len(v) == 1:
                total += v[0]
                continue
            s = 0.0
            for _ in range(len(v)):
                s += v[rng.below(len(v))]
            total += s / len(v) if v else 0.0
        means.append(total / n)
    means.sort()
    alpha = 1.0 - level
    out["low"] = quantile(means, alpha / 2)
    out["high"] = quantile(means, 1 - alpha / 2)
    return out


def f1_of(truth, predicted):
    truth = {tuple(sorted(e)) for e in truth}
    predicted = {tuple(sorted(e)) for e in predicted}
    tp = len(truth & predicted)
    fp = len(predicted) - tp
    fn = len(truth) - tp
    p = 0.0 if not predicted else tp / (tp + fp)
    r = 0.0 if not truth else tp / (tp + fn)
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def samples_case(spec, resamples, seed, level):
    f1 = []  # f1[i][s]
    majority, best = [], []
    variance_sum = 0.0
    for item in spec["items"]:
        truth, samples = item["truth"], item["samples"]
        n = len(samples)
        scores = [f1_of(truth, s if s is not None else []) for s in samples]
        f1.append(scores)
        votes = {}
        for s in samples:
            for e in {tuple(sorted(e)) for e in (s or [])}:
                votes[e] = votes.get(e, 0) + 1
        majority.append(f1_of(truth, [e for e, c in votes.items() if 2 * c > n]))
        best.append(max(scores))  # the first maximum's value: ties do not change it
        if n > 1:
            m = mean(scores)
            ss = 0.0
            for x in scores:
                ss += (x - m) * (x - m)
            variance_sum += ss / (n - 1)
    out = {"f1": f1, "majority_f1": mean(majority), "best_f1": mean(best)}
    out["within_item_sd_f1"] = math.sqrt(variance_sum / len(f1)) if f1 and len(f1[0]) > 1 else 0.0
    out["mean_f1"] = bootstrap_two_level(f1, resamples, seed, level)
    return out


def main(argv):
    if argv[1:] == ["--self-test"]:
        rng = SplitMix64(1234567)
        got = [rng.next() for _ in range(2)]
        assert got == [6457827717110365317, 3203168211198807973], got
        print("ok")
        return 0
    spec = json.loads(argv[1])
    if isinstance(spec, list):  # several cases in one run: a list of answers
        print(json.dumps([run(s) for s in spec]))
    else:
        print(json.dumps(run(spec)))
    return 0


def run(spec):
    resamples = spec.get("resamples", 10000)
    seed = spec.get("seed", 1)
    level = spec.get("level", 0.95)
    if spec["case"] == "bootstrap":
        out = bootstrap_mean(spec["values"], resamples, seed, level)
        if not spec.get("with_resamples", False):
            del out["indices"], out["means"]
        return out
    if spec["case"] == "two_level":
        return bootstrap_two_level(spec["values"], resamples, seed, level)
    if spec["case"] == "samples":
        return samples_case(spec, resamples, seed, level)
    if spec["case"] == "paired":
        return paired_test(spec["a"], spec["b"], resamples, seed, level)
    raise SystemExit("unknown case " + spec["case"])


if __name__ == "__main__":
    sys.exit(main(sys.argv))
