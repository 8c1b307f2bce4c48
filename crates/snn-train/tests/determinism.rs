//! With the default (deterministic) products, training gives the same bits on every
//! instruction set and thread count: the test re-runs this binary's [`training_steps`] in
//! subprocesses, one per forced `SNN_TRAIN_SIMD` level the CPU has and per
//! `RAYON_NUM_THREADS`, and compares the weights they end with.

use std::process::Command;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use snn_train::loss::LossConfig;
use snn_train::model::{NetworkConfig, NeuronKind};
use snn_train::simd::{self, Products, Simd};

fn random(shape: [usize; 3], rng: &mut StdRng, low: f32, high: f32, device: &Device) -> Tensor<3> {
    let values: Vec<f32> = (0..shape.iter().product()).map(|_| rng.random_range(low..high)).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// FNV-1a over the bits of every value.
fn digest(values: impl IntoIterator<Item = f32>) -> u64 {
    values.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, v| (h ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3))
}

/// Four Adam steps of a spiking and a ReLU network (20 windows: two batch chunks, so two
/// threads split the work), Huber + Pearson loss; prints the level, the thread count and a
/// digest of the weights. Run by the test below as a subprocess.
#[test]
#[ignore = "a subprocess of every_simd_level_and_thread_count_trains_the_same_bits"]
fn training_steps() {
    let device = Device::flex().autodiff();
    let mut digests = Vec::new();
    for (seed, neuron) in [(11, NeuronKind::Spiking), (12, NeuronKind::Relu)] {
        let config = NetworkConfig {
            neuron,
            hidden: vec![40, 36],
            recurrent: vec![false, true],
            surrogate_slope: 30.0,
            leak_init: [1.5, 0.5],
            threshold_init: 0.5,
        };
        let mut model = config.init(6, 3, seed, &device);
        let mut optim = AdamConfig::new().init();
        let loss =
            LossConfig { warmup_steps: 10, huber_delta: 1.0, pearson_weight: 0.5, integral: None, windows: None };
        let mut rng = StdRng::seed_from_u64(seed);
        for _ in 0..4 {
            let x = random([20, 120, 6], &mut rng, -1.0, 2.5, &device);
            let y = random([20, 120, 3], &mut rng, -1.0, 1.0, &device);
            let value = loss.loss(model.forward(x), y);
            let grads = GradientsParams::from_grads(value.backward(), &model);
            model = optim.step(1e-2, model, grads);
        }
        digests.push(digest(model.parameters().into_iter().flat_map(|(_, values)| values)));
    }
    assert_eq!(simd::products(), Products::Deterministic(simd::level()));
    println!("level={} threads={} digests={digests:016x?}", simd::level().name(), rayon::current_num_threads());
}

#[test]
fn every_simd_level_and_thread_count_trains_the_same_bits() {
    let mut runs = Vec::new();
    for level in Simd::ALL {
        if !level.available() {
            println!("skipping {}: this CPU does not have it", level.name());
            continue;
        }
        for threads in [1, 2] {
            // glibc picks its libm (expf in the leak sigmoid) by CPU too; at the baseline
            // level, also hide FMA and AVX from glibc, as on a CPU without them.
            let hide =
                if level == Simd::Baseline && threads == 2 { "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F" } else { "" };
            let output = Command::new(std::env::current_exe().unwrap())
                .args(["--exact", "training_steps", "--ignored", "--nocapture", "--test-threads=1"])
                .env_remove("SNN_TRAIN_DETERMINISTIC")
                .env("SNN_TRAIN_SIMD", level.name())
                .env("RAYON_NUM_THREADS", threads.to_string())
                .env("GLIBC_TUNABLES", hide)
                .output()
                .unwrap();
            let stdout = String::from_utf8_lossy(&output.stdout);
            assert!(output.status.success(), "{}: {stdout}{}", level.name(), String::from_utf8_lossy(&output.stderr));
            // libtest prints the test's name on the same line, before it.
            let line = stdout
                .lines()
                .find_map(|l| l.find("level=").map(|at| &l[at..]))
                .expect("the subprocess reports its digests");
            println!("{line}{}", if hide.is_empty() { "" } else { " (glibc without FMA/AVX)" });
            let (reported, digests) = line.split_once(" digests=").unwrap();
            assert_eq!(reported, format!("level={} threads={threads}", level.name()), "the level and threads forced");
            runs.push((line.to_owned(), digests.to_owned()));
        }
    }
    assert!(runs.len() >= 2);
    for (line, digests) in &runs {
        assert_eq!(digests, &runs[0].1, "{line} differs from {}", runs[0].0);
    }
}
