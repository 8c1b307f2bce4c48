"""Runs a NIR graph written by `snn-train export --nir` in Norse over the export's parity
flight and compares it with snn-infer's run recorded in the parity vector.

    norse_parity.py GRAPH.nir PARITY.csv PREFIX

PREFIX is the parity vector's column prefix of the network: `est` (estimator) or `ctrl`
(controller). Norse reads the graph with `norse.torch.from_nir` at the graph's `dt`
metadata; its box CubaLIF steps as snn-infer's neuron does (the fresh current enters the
voltage in the same step, reset to 0 at the spike), so the two agree up to f32 rounding.
Exits 1 when fewer than 99% of the steps have identical per-layer spike counts or an
output is further than 1e-3 (physical units) from snn-infer's.
"""

import csv
import sys

import nir
import norse.torch
import numpy as np
import torch

SPIKE_STEPS_AGREEING = 0.99
OUTPUT_TOLERANCE = 1e-3


def text(values):
    return [v.decode() if isinstance(v, bytes) else str(v) for v in np.atleast_1d(values)]


def main(graph_path, parity_path, prefix):
    graph = nir.read(graph_path)
    meta = graph.metadata
    dt = float(np.asarray(meta["dt"]))
    input_scale = np.asarray(meta["input_scale"], np.float32)
    output_scale = np.asarray(meta["output_scale"], np.float32)
    inputs, outputs = text(meta["input_channels"]), text(meta["output_channels"])
    rows = list(csv.DictReader(open(parity_path)))
    # The network sees x·c_x and produces y·c_y.
    x = np.array([[float(r[f"{prefix}_in_{c}"]) for c in inputs] for r in rows], np.float32) * input_scale
    y_infer = np.array([[float(r[f"{prefix}_out_{c}"]) for c in outputs] for r in rows], np.float32)
    layers = sorted((k for k, n in graph.nodes.items() if isinstance(n, nir.CubaLIF)))
    spikes_infer = np.array([[int(r[f"{prefix}_spikes_layer{i}"]) for i in range(len(layers))] for r in rows])

    module = norse.torch.from_nir(graph, dt=dt)
    counts = {}
    for name in layers:
        def record(_module, _input, output, name=name):
            counts[name] = int(output[0].sum())
        getattr(module, name).register_forward_hook(record)
    state, y_norse, spikes_norse = None, [], []
    with torch.no_grad():
        for step in range(len(x)):
            y, state = module(torch.from_numpy(x[step : step + 1]), state)
            y_norse.append(y.numpy()[0] / output_scale)
            spikes_norse.append([counts[name] for name in layers])
    y_norse, spikes_norse = np.array(y_norse), np.array(spikes_norse)

    same = (spikes_norse == spikes_infer).all(axis=1)
    first = int(np.argmin(same)) if not same.all() else len(same)
    error = np.abs(y_norse - y_infer).max(axis=0)
    rms = np.sqrt(((y_norse - y_infer) ** 2).mean(axis=0))
    print(
        f"{graph_path} in Norse {norse.__version__} over {len(x)} steps at dt = {dt} s: "
        f"per-layer spike counts identical on {same.mean() * 100:.2f}% of steps (first difference at step {first}); "
        f"spikes Norse {spikes_norse.sum(axis=0).tolist()} vs snn-infer {spikes_infer.sum(axis=0).tolist()}; "
        f"outputs {outputs}: max |Δ| {error.tolist()}, RMS {rms.tolist()}"
    )
    if same.mean() < SPIKE_STEPS_AGREEING or error.max() > OUTPUT_TOLERANCE:
        print(f"FAILED: needs ≥ {SPIKE_STEPS_AGREEING:.0%} of steps agreeing and outputs within {OUTPUT_TOLERANCE}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
