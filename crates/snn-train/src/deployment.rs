//! A cascade as it is deployed: an exported artifact loaded and checked ([`Deployed`]), and
//! the one constructor of a cascade's onboard networks ([`onboard_networks`]) that export's
//! end-to-end parity check and the lab's evaluation both fly.

use std::path::{Path, PathBuf};

use snn_infer::artifact::{Artifact, ArtifactError, NeuronKind};
use snn_infer::cascade::{NetworkController, NetworkEstimator};
use snn_infer::flight::{Controller, Estimator};
use snn_infer::runtime::{AnnVecs, DenseAnn, EventSnn, LifVecs};

use crate::error::{Error, Result};

/// 4-byte aligned words of an artifact, as firmware holds an aligned `include_bytes!`.
pub fn aligned_words(bytes: &[u8]) -> Vec<u32> {
    bytes.chunks(4).map(|c| u32::from_le_bytes(c.try_into().unwrap_or([0; 4]))).collect()
}

/// An exported cascade artifact, loaded and checked.
#[derive(Debug, Clone)]
pub struct Deployed {
    pub name: String,
    pub path: PathBuf,
    pub bytes: usize,
    words: Vec<u32>,
}

impl Deployed {
    /// Reads an artifact that holds an estimator and a controller of one kind.
    pub fn load(name: &str, path: &Path) -> Result<Deployed> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let deployed = Deployed {
            name: name.to_owned(),
            path: path.to_path_buf(),
            bytes: bytes.len(),
            words: aligned_words(&bytes),
        };
        // Checked once: every later construction of its runtimes succeeds.
        deployed.onboard(1.0)?;
        Ok(deployed)
    }

    pub fn artifact(&self) -> Result<Artifact<'_>> {
        Artifact::parse(bytemuck::cast_slice(&self.words)).map_err(|e| Error::file(&self.path, e.to_string()))
    }

    /// Spiking networks (else ReLU).
    pub fn spiking(&self) -> bool {
        self.artifact().ok().and_then(|a| a.estimator()).is_some_and(|e| e.kind == NeuronKind::Spiking)
    }

    /// Fresh onboard networks as they fly (see [`onboard_networks`]).
    pub fn onboard(&self, sample_period_s: f32) -> Result<(Box<dyn Estimator + '_>, Box<dyn Controller + '_>)> {
        onboard_networks(&self.artifact()?, sample_period_s, &self.path)
    }
}

/// The onboard estimator and controller of a cascade artifact as they fly: event-driven
/// runtimes for spiking networks, the dense ANN runtime for ReLU ones. `origin` names the
/// artifact in errors.
pub fn onboard_networks<'a>(
    artifact: &Artifact<'a>,
    sample_period_s: f32,
    origin: &Path,
) -> Result<(Box<dyn Estimator + 'a>, Box<dyn Controller + 'a>)> {
    let bad = |e: ArtifactError| Error::file(origin, e.to_string());
    let (Some(e), Some(c)) = (artifact.estimator(), artifact.controller()) else {
        return Err(Error::file(origin, "a cascade needs an estimator and a controller"));
    };
    if e.kind != c.kind {
        return Err(Error::file(origin, "a cascade mixes a spiking and an ANN network"));
    }
    let (ne, nc) = (e.hidden_neurons(), c.hidden_neurons());
    Ok(match e.kind {
        NeuronKind::Spiking => (
            Box::new(
                NetworkEstimator::new(e, EventSnn::new(e, LifVecs::new(ne)).map_err(bad)?, sample_period_s)
                    .map_err(bad)?,
            ),
            Box::new(NetworkController::new(c, EventSnn::new(c, LifVecs::new(nc)).map_err(bad)?).map_err(bad)?),
        ),
        NeuronKind::Relu => (
            Box::new(
                NetworkEstimator::new(e, DenseAnn::new(e, AnnVecs::new(ne)).map_err(bad)?, sample_period_s)
                    .map_err(bad)?,
            ),
            Box::new(NetworkController::new(c, DenseAnn::new(c, AnnVecs::new(nc)).map_err(bad)?).map_err(bad)?),
        ),
    })
}
