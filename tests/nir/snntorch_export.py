"""Builds a small spiking network in snnTorch, writes it with `snntorch.export_to_nir`, and
records snnTorch's own run of it, for `snn-train import-nir` to be checked against.

    snntorch_export.py OUT_DIR

Writes OUT_DIR/snntorch.nir and OUT_DIR/reference.csv: per step the network's inputs
(`in_0`…), snnTorch's outputs (`out_0`…) and spike count per layer (`spikes_layer0`…).
The network is 6 → Synaptic(24) → Synaptic(24) → 3, bias-free, with a leak pair and a
threshold per neuron, reset to zero in the step of the spike (`reset_delay=False`): the
neuron snn-infer runs. snnTorch writes its time constants for dt = 1e-4 s.
"""

import csv
import os
import sys

import nir
import numpy as np
import snntorch
import snntorch.utils
import torch
from snntorch.export_nir import export_to_nir

INPUTS, HIDDEN, OUTPUTS, STEPS = 6, 24, 3, 3000


def synaptic(generator):
    def uniform(low, high):
        return low + (high - low) * torch.rand(HIDDEN, generator=generator)

    return snntorch.Synaptic(
        alpha=uniform(0.5, 0.95),
        beta=uniform(0.5, 0.95),
        threshold=uniform(0.5, 1.5),
        reset_mechanism="zero",
        reset_delay=False,
        init_hidden=True,
    )


def main(out_dir):
    generator = torch.Generator().manual_seed(14)
    torch.manual_seed(14)
    first, second, readout = (
        torch.nn.Linear(INPUTS, HIDDEN, bias=False),
        torch.nn.Linear(HIDDEN, HIDDEN, bias=False),
        torch.nn.Linear(HIDDEN, OUTPUTS, bias=False),
    )
    with torch.no_grad():
        second.weight.mul_(3.0)  # spikes into the second layer need the larger drive
    lif0, lif1 = synaptic(generator), synaptic(generator)
    net = torch.nn.Sequential(first, lif0, second, lif1, readout)
    os.makedirs(out_dir, exist_ok=True)
    graph = export_to_nir(net, torch.zeros(1, INPUTS), model_name=None, ignore_dims=[0])
    nir.write(os.path.join(out_dir, "snntorch.nir"), graph)

    # A smooth random drive, like sensor signals.
    rng = np.random.default_rng(14)
    noise = rng.normal(size=(STEPS, INPUTS)).astype(np.float32)
    drive = np.zeros_like(noise)
    for t in range(1, STEPS):
        drive[t] = 0.95 * drive[t - 1] + 0.6 * noise[t]
    snntorch.utils.reset(net)
    rows = []
    with torch.no_grad():
        for t in range(STEPS):
            h0 = lif0(first(torch.from_numpy(drive[t : t + 1])))
            h1 = lif1(second(h0))
            y = readout(h1)
            rows.append([*drive[t], *y[0].numpy(), int(h0.sum()), int(h1.sum())])
    header = [f"in_{i}" for i in range(INPUTS)] + [f"out_{o}" for o in range(OUTPUTS)] + ["spikes_layer0", "spikes_layer1"]
    with open(os.path.join(out_dir, "reference.csv"), "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    spikes = np.array([r[-2:] for r in rows])
    print(
        f"snnTorch {snntorch.__version__}: wrote {out_dir}/snntorch.nir; {STEPS} steps, "
        f"spike rate per layer {(spikes.sum(axis=0) / (STEPS * HIDDEN)).round(3).tolist()}"
    )


if __name__ == "__main__":
    main(sys.argv[1])
