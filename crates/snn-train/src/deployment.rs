//! A cascade as it is deployed: an exported artifact loaded and checked ([`Deployed`]), and
//! the one constructor of a cascade's onboard networks ([`onboard_cascade`]) that export's
//! end-to-end parity check and the lab's evaluation both fly.

use std::path::{Path, PathBuf};

use snn_infer::artifact::{Artifact, ArtifactBuf, ArtifactError, NeuronKind};
use snn_infer::cascade::{Cascade, NetworkController, NetworkEstimator};
use snn_infer::fixed::FixedEventSnn;
use snn_infer::runtime::{AnnVecs, DenseAnn, EventSnn, LifVecs, NetworkRuntime};

use crate::error::{Error, Result};

/// A runtime of either kind, picked from the artifact.
pub type HostRuntime<'a> = Box<dyn NetworkRuntime + 'a>;

/// The cascade of an artifact as it flies onboard, on host memory.
pub type HostCascade<'a> = Cascade<NetworkEstimator<HostRuntime<'a>>, NetworkController<HostRuntime<'a>>>;

/// An exported cascade artifact, loaded and checked.
#[derive(Debug, Clone)]
pub struct Deployed {
    pub name: String,
    pub path: PathBuf,
    pub bytes: usize,
    buffer: ArtifactBuf,
}

impl Deployed {
    /// Reads an artifact that holds an estimator and a controller of one kind.
    pub fn load(name: &str, path: &Path) -> Result<Deployed> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let deployed = Deployed {
            name: name.to_owned(),
            path: path.to_path_buf(),
            bytes: bytes.len(),
            buffer: ArtifactBuf::new(&bytes),
        };
        // Checked once: every later construction of its runtimes succeeds.
        deployed.cascade()?;
        Ok(deployed)
    }

    pub fn artifact(&self) -> Result<Artifact<'_>> {
        self.buffer.parse().map_err(|e| Error::file(&self.path, e.to_string()))
    }

    /// The kind of its networks (both are of one kind).
    pub fn kind(&self) -> Option<NeuronKind> {
        self.artifact().ok().and_then(|a| a.estimator()).map(|e| e.kind)
    }

    /// Spiking networks, `f32` or fixed-point (else ReLU).
    pub fn spiking(&self) -> bool {
        self.kind().is_some_and(NeuronKind::is_spiking)
    }

    /// A fresh cascade as it flies (see [`onboard_cascade`]).
    pub fn cascade(&self) -> Result<HostCascade<'_>> {
        onboard_cascade(&self.artifact()?, &self.path)
    }
}

/// The cascade of an artifact as it flies: its onboard configuration, event-driven runtimes
/// for spiking networks (`f32` or fixed-point), the dense ANN runtime for ReLU ones. `origin` names the artifact in
/// errors.
pub fn onboard_cascade<'a>(artifact: &Artifact<'a>, origin: &Path) -> Result<HostCascade<'a>> {
    let bad = |e: ArtifactError| Error::file(origin, e.to_string());
    let (Some(e), Some(c)) = (artifact.estimator(), artifact.controller()) else {
        return Err(Error::file(origin, "a cascade needs an estimator and a controller"));
    };
    if e.kind != c.kind {
        return Err(Error::file(origin, "a cascade mixes a spiking and an ANN network"));
    }
    let runtime = |network| -> Result<HostRuntime<'a>> {
        let n = snn_infer::artifact::Network::hidden_neurons(&network);
        Ok(match network.kind {
            NeuronKind::Spiking => Box::new(EventSnn::new(network, LifVecs::new(n)).map_err(bad)?),
            NeuronKind::FixedSpiking => Box::new(FixedEventSnn::new(network, LifVecs::new(n)).map_err(bad)?),
            NeuronKind::Relu => Box::new(DenseAnn::new(network, AnnVecs::new(n)).map_err(bad)?),
        })
    };
    let onboard = artifact.onboard();
    let estimator = NetworkEstimator::new(runtime(e)?, onboard).map_err(bad)?;
    let controller = NetworkController::new(runtime(c)?, onboard).map_err(bad)?;
    Ok(Cascade::new(estimator, controller, onboard))
}
