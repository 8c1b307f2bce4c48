#!/usr/bin/env python3
"""compare.py VARIANT...: key figures of each variant's seed-N/report/figures.csv as 'mean (range)'."""
import csv, sys, os
ROWS = [
    ("Real logs, held out (mean of 3 logs): pitch (RLS)", "Real flight logs (RMSE (°))", "mean of the logs", "Pitch (RLS-filtered)", "SNN (real + sim, log held out)"),
    ("… roll", "Real flight logs (RMSE (°))", "mean of the logs", "Roll", "SNN (real + sim, log held out)"),
    ("… yaw from the first row", "Real flight logs (RMSE (°))", "mean of the logs", "Yaw (from yaw rate)", "SNN (real + sim, log held out)"),
    ("… yaw re-anchored per segment", "Real flight logs (RMSE (°))", "mean of the logs", "Yaw (from yaw rate, re-anchored per segment)", "SNN (real + sim, log held out)"),
    ("… pitch (RLS), ANN", "Real flight logs (RMSE (°))", "mean of the logs", "Pitch (RLS-filtered)", "ANN (real + sim, log held out)"),
    ("… roll, ANN", "Real flight logs (RMSE (°))", "mean of the logs", "Roll", "ANN (real + sim, log held out)"),
    ("Real logs, simulation-only SNN: pitch (RLS)", "Real flight logs (RMSE (°))", "mean of the logs", "Pitch (RLS-filtered)", "SNN (sim)"),
    ("… roll", "Real flight logs (RMSE (°))", "mean of the logs", "Roll", "SNN (sim)"),
    ("Simulated test flights: pitch (RLS)", "Offline replay on held-out flights (RMSE (°))", "Pitch-offset", "Pitch (RLS-filtered)", "SNN"),
    ("… roll", "Offline replay on held-out flights (RMSE (°))", "Pitch-offset", "Roll", "SNN"),
    ("… yaw re-anchored per segment", "Offline replay on held-out flights (RMSE (°))", "Pitch-offset", "Yaw (from yaw rate, re-anchored per segment)", "SNN"),
    ("Closed loop: pitch tracking", "Closed loop in the simulator (the paper's Table 1 setting) (RMSE (°))", "Pitch-offset", "Pitch tracking", "SNN"),
    ("… yaw tracking", "Closed loop in the simulator (the paper's Table 1 setting) (RMSE (°))", "Yaw-offset", "Yaw tracking", "SNN"),
    ("Sensitivity, ±0.5 LSB: roll (°)", "Sensitivity (RMS change)", "snn-pitch", "roll (°)", "±0.5 LSB noise"),
    ("… pitch (°)", "Sensitivity (RMS change)", "snn-pitch", "pitch (°)", "±0.5 LSB noise"),
    ("… yaw rate (°/s)", "Sensitivity (RMS change)", "snn-pitch", "yaw rate (°/s)", "±0.5 LSB noise"),
    ("… spikes kept, estimator (%)", "Sensitivity (RMS change)", "snn-pitch", "spikes kept, estimator (%)", "±0.5 LSB noise"),
    ("Sensitivity, 2^-11 rounding: pitch (°)", "Sensitivity (RMS change)", "snn-pitch", "pitch (°)", "2^-11 rounding"),
    ("Sensitivity, int16 cascade ±0.5 LSB: pitch (°)", "Sensitivity (RMS change)", "snn-pitch-int16", "pitch (°)", "±0.5 LSB noise"),
]
runs = "/work/exp/runs"
variants = sys.argv[1:]
def load(v, s):
    with open(f"{runs}/{v}/seed-{s}/report/figures.csv") as f:
        return {(r["table"], r["instance"], r["signal"], r["column"]): float(r["value"]) for r in csv.DictReader(f)}
data = {v: [load(v, s) for s in (1, 2, 3) if os.path.exists(f"{runs}/{v}/seed-{s}/report/figures.csv")] for v in variants}
print("| Figure | " + " | ".join(variants) + " |")
print("|---|" + "---:|" * len(variants))
for label, *key in ROWS:
    cells = []
    for v in variants:
        if key[1] == "mean of the logs":
            def get(d):
                xs = [x for (t, i, sg, c), x in d.items() if t == key[0] and i.endswith(".csv") and sg == key[2] and c == key[3]]
                return sum(xs) / len(xs) if len(xs) == 3 else None
            vals = [get(d) for d in data[v]]
        else:
            vals = [d.get(tuple(key)) for d in data[v]]
        vals = [x for x in vals if x is not None]
        cells.append(f"{sum(vals)/len(vals):.2f} ({max(vals)-min(vals):.2f})" if vals else "—")
    print(f"| {label} | " + " | ".join(cells) + " |")

import re
def parity(v, s, cascade):
    text = open(f"{runs}/{v}/seed-{s}/report/report.md").read()
    i = text.find(f"**{cascade}**")
    if i < 0: return None
    row = re.search(r"\| fixed dense SNN \| estimator \|[^\n]*", text[i:]).group(0)
    last = row.strip("|").split("|")[-1]
    one, free = re.findall(r"([0-9.]+) \(≤ [0-9.]+\) / ([0-9.]+)", last)[0]
    return float(one), float(free)
for label, cascade, idx in [("int16 estimator, free-running RMS vs f32 (target ≤ 1)", "snn-pitch-int16", 1), ("int8 estimator, one-step RMS (gate ≤ 0.5)", "snn-pitch-int8", 0)]:
    cells = []
    for v in variants:
        vals = [parity(v, s, cascade) for s in (1, 2, 3) if os.path.exists(f"{runs}/{v}/seed-{s}/report/report.md")]
        vals = [x[idx] for x in vals if x]
        cells.append(f"{sum(vals)/len(vals):.2f} ({max(vals)-min(vals):.2f})" if vals else "—")
    print(f"| {label} | " + " | ".join(cells) + " |")

# The frequency table of each seed's report.md (older binaries did not write it to figures.csv).
import re
def sweep(v, s):
    out = {}
    path = f"{runs}/{v}/seed-{s}/report/report.md"
    if not os.path.exists(path):
        return out
    text = open(path).read()
    part = text.split("## Flapping-frequency generalisation")[1].split("\n## ")[0]
    for line in part.splitlines():
        m = re.match(r"\| (\d\.\d\d) \| ([\d.]+) ± [^|]*\| ([\d.]+) ± ", line)
        if m:
            out[m.group(1)] = float(m.group(3)) / float(m.group(2))
    return out
for f in ("2.00", "3.00", "4.00"):
    cells = []
    for v in variants:
        xs = [sweep(v, s).get(f) for s in (1, 2, 3)]
        xs = [x for x in xs if x is not None]
        cells.append(f"{sum(xs)/len(xs):.2f} ({max(xs)-min(xs):.2f})" if xs else "—")
    print(f"| CPG-aware SNN / PID pitch tracking at {f} Hz (target ≤ 1.3) | " + " | ".join(cells) + " |")
