//! Generation speed of the default dataset (configs/datagen.toml, ~160 min of flight):
//! wall time and real-time factor. `cargo bench -p datagen --bench generate`.

use std::path::Path;

use datagen::dataset::{DatasetConfig, generate};

fn main() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let config_path = repo.join("configs/datagen.toml");
    let config = DatasetConfig::load(&config_path).expect("default config loads");
    let mut best = f64::INFINITY;
    for run in 0..3 {
        let out = std::env::temp_dir().join(format!("datagen-bench-{}-{run}", std::process::id()));
        let summary = generate(&config_path, &config, &out, &|_, _| {}).expect("generation succeeds");
        println!(
            "run {run}: {} flights, {:.1} min of flight in {:.2} s wall: {:.0}× real time",
            summary.flights,
            summary.minutes,
            summary.wall_s,
            summary.real_time_factor()
        );
        best = best.min(summary.wall_s);
        let _ = std::fs::remove_dir_all(&out);
    }
    let minutes = datagen::dataset::plan(&config).iter().map(|f| f64::from(f.duration_s)).sum::<f64>() / 60.0;
    println!(
        "best of 3: {best:.2} s for {minutes:.1} min ({:.0}× real time) on {} threads",
        minutes * 60.0 / best,
        rayon::current_num_threads()
    );
}
