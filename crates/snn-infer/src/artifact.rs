//! The artifact a trained cascade is exported into: a versioned, checksummed blob of 32-bit
//! little-endian words that firmware embeds with `include_bytes!` and reads in place.
//!
//! Layout (word offsets):
//!
//! ```text
//! 0..2   magic "SNNINFER"            4        network count N (1 or 2: estimator, controller)
//! 2      format version (2)          5        word offset of the onboard section
//! 3      length in words, checksum included   6..6+N   word offset of each network section
//! …      the onboard section, then the network sections, back to back
//! last   FNV-1a (32-bit) of every byte before it
//! ```
//!
//! The onboard section is the configuration firmware needs besides the networks
//! ([`OnboardConfig`]: sample rate, IMU mounting, gyro-bias calibration, CPG, servo
//! calibration and limits, failsafe limits), written by the exporter from the stack config,
//! so that a firmware copies no constant of the training side. Which channels the
//! controller drives is its output channels (pitch and/or yaw offsets, or both pulses).
//!
//! A network section: kind (1 spiking, 2 ReLU), inputs, outputs, layer count L, the input
//! and output channel codes ([`Channel`]), then `(neurons, recurrent)` per layer, then the
//! `f32` data: input scale `c_x`, output scale `c_y`; per layer the input weights by source
//! (`[fan_in][neurons]`, so the weights of one input — one spiking neuron of the layer
//! below — are contiguous), the recurrent weights by source (`[neurons][neurons]`) when
//! recurrent, and for spiking layers the current leak, voltage leak and threshold (already
//! through their sigmoid and relu); last the readout by source (`[neurons][outputs]`).
//!
//! A fixed-point network section (kind 3, [`crate::fixed`]) has the same header, channels
//! and layer sizes, then four words — weight bits (16 or 8), input fraction bits `G`,
//! readout fraction bits, readout shift — and the `f32` scales `c_x`, `c_y`; per layer three
//! words (input shift, recurrent shift, the fraction bits `F` of its state unit as an
//! `i32`), the input and recurrent weights by source as
//! `i16` or `i8` packed little-endian into words (zero-padded to a whole word), then the
//! current leak and voltage leak (`i32`, Q31) and the threshold (`i32`, in the layer's
//! state unit); last the readout weights, packed likewise.
//!
//! Everything is checked once, at [`Artifact::parse`] — channel codes decoded, sections
//! contiguous and ending at the checksum, values finite, fixed-point shifts and leaks in
//! range, the onboard configuration valid — so the step path indexes without checks that
//! could fail.

use crate::channel::Channel;
use crate::onboard::{ONBOARD_WORDS, OnboardConfig};

#[cfg(target_endian = "big")]
compile_error!("artifacts are little-endian words read in place: big-endian targets are not supported");

/// Leading bytes of every artifact.
pub const MAGIC: [u8; 8] = *b"SNNINFER";
/// The layout version this runtime reads.
pub const VERSION: u32 = 2;
/// Most hidden layers a network may have.
pub const MAX_LAYERS: usize = 4;
/// Most inputs, and most outputs, a network may have.
pub const MAX_IO: usize = 16;

/// Neuron kind (and number format) of a network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NeuronKind {
    /// CUBA-LIF, `f32`.
    Spiking = 1,
    /// ReLU, `f32`.
    Relu = 2,
    /// CUBA-LIF, fixed point: integer weights, currents, voltages, leaks and thresholds
    /// ([`crate::fixed`]).
    FixedSpiking = 3,
}

impl NeuronKind {
    /// Whether its neurons spike (either number format).
    pub fn is_spiking(self) -> bool {
        matches!(self, NeuronKind::Spiking | NeuronKind::FixedSpiking)
    }
}

/// Largest left shift of a spike-driven fixed-point weight (`|w| ≤ 2¹⁵`, so `w << shift`
/// stays within `i32`).
pub const MAX_WEIGHT_SHIFT: u32 = 16;
/// Largest fraction bits of a fixed-point network's inputs and readout.
pub const MAX_FRAC_BITS: u32 = 30;

/// Fixed-point weights by source, borrowed from the artifact.
#[derive(Debug, Clone, Copy)]
pub enum Weights<'a> {
    /// 16-bit weights.
    I16(&'a [i16]),
    /// 8-bit weights.
    I8(&'a [i8]),
}

impl Default for Weights<'_> {
    fn default() -> Self {
        Weights::I16(&[])
    }
}

impl Weights<'_> {
    /// Number of weights.
    pub fn len(&self) -> usize {
        match self {
            Weights::I16(w) => w.len(),
            Weights::I8(w) => w.len(),
        }
    }

    /// Whether it holds no weight.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The weight at `index`, widened.
    pub fn get(&self, index: usize) -> Option<i32> {
        match self {
            Weights::I16(w) => w.get(index).map(|v| i32::from(*v)),
            Weights::I8(w) => w.get(index).map(|v| i32::from(*v)),
        }
    }
}

/// A fixed-point weight matrix: the weights by source and the shift that brings a product
/// into the state unit of the layer it feeds ([`crate::fixed`] says which way).
#[derive(Debug, Clone, Copy, Default)]
pub struct FixedMatrix<'a> {
    /// The weights, row by source (`[sources][targets]`).
    pub by_source: Weights<'a>,
    /// Right shift of the summed products (the first layer's input) or left shift of each
    /// spike-driven weight, bits.
    pub shift: u32,
}

/// The fixed-point data of one hidden layer (empty in `f32` networks).
#[derive(Debug, Clone, Copy, Default)]
pub struct FixedLayer<'a> {
    /// Fraction bits `F` of the layer's state unit `2^-F` (currents, voltages, thresholds):
    /// the runtime does not need it; host tools convert states with it.
    pub state_frac_bits: i32,
    /// `[fan_in][neurons]`.
    pub input: FixedMatrix<'a>,
    /// `[neurons][neurons]`, when recurrent.
    pub recurrent: Option<FixedMatrix<'a>>,
    /// Q31: `α·2³¹`, `β·2³¹`, rounded, in `0..=i32::MAX`.
    pub current_leak: &'a [i32],
    /// The voltage leak `β·2³¹` per neuron, Q31 (as the current leak).
    pub voltage_leak: &'a [i32],
    /// In the layer's state unit.
    pub threshold: &'a [i32],
}

/// The fixed-point data of a network besides its layers (zero in `f32` networks).
#[derive(Debug, Clone, Copy, Default)]
pub struct FixedNetwork<'a> {
    /// 16 or 8.
    pub weight_bits: u32,
    /// An input is held as `round(x·c_x·2^input_frac_bits)`.
    pub input_frac_bits: u32,
    /// A scaled output is `y_q · 2^-readout_frac_bits`.
    pub readout_frac_bits: u32,
    /// `[last neurons][outputs]`.
    pub readout: FixedMatrix<'a>,
}

/// Why an artifact was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArtifactError {
    /// Shorter than its header or than it says.
    Truncated,
    /// Not 4-byte aligned in memory (embed it with [`Aligned`]).
    Misaligned,
    /// Does not start with [`MAGIC`]: not an artifact.
    BadMagic,
    /// A format version other than [`VERSION`] (the one it holds): re-export it.
    UnsupportedVersion(u32),
    /// The checksum does not match: corrupted.
    Corrupted,
    /// A field holds an impossible value (which field, by name).
    Malformed(&'static str),
    /// A weight or constant is NaN or infinite.
    NonFinite,
    /// A channel code no [`Channel`] has.
    UnknownChannel(u32),
    /// A value of the onboard section is out of range (its config key).
    InvalidOnboard(&'static str),
    /// A controller reads a channel the cascade does not produce onboard.
    UnavailableInput(Channel),
    /// A network's inputs or outputs are not what its place in the cascade needs.
    Wiring(&'static str),
    /// The network's size differs from what the runtime was built for.
    SizeMismatch {
        /// Hidden neurons (or units) the runtime's storage holds.
        expected: usize,
        /// Hidden neurons (or units) the network has.
        found: usize,
    },
}

impl core::fmt::Display for ArtifactError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ArtifactError::Truncated => f.write_str("artifact is truncated"),
            ArtifactError::Misaligned => f.write_str("artifact is not 4-byte aligned in memory"),
            ArtifactError::BadMagic => f.write_str("not an snn-infer artifact (bad magic)"),
            ArtifactError::UnsupportedVersion(v) => write!(
                f,
                "artifact format version {v}, this runtime reads {VERSION}: re-export it with `snn-train export`"
            ),
            ArtifactError::Corrupted => f.write_str("artifact checksum mismatch (corrupted)"),
            ArtifactError::Malformed(field) => write!(f, "artifact field `{field}` is out of range"),
            ArtifactError::NonFinite => f.write_str("artifact holds a NaN or infinite value"),
            ArtifactError::UnknownChannel(code) => {
                write!(f, "artifact names channel code {code}, which does not exist")
            }
            ArtifactError::InvalidOnboard(key) => write!(f, "artifact's onboard `{key}` is out of range"),
            ArtifactError::UnavailableInput(channel) => write!(
                f,
                "controller input `{}` is not produced onboard (the cascade supplies the IMU, roll, pitch, yaw, \
                 the references and the yaw error)",
                channel.name()
            ),
            ArtifactError::Wiring(what) => write!(f, "network wiring: {what}"),
            ArtifactError::SizeMismatch { expected, found } => {
                write!(f, "network has {found} hidden neurons, the runtime was built for {expected}")
            }
        }
    }
}

/// 4-byte aligned storage for an embedded artifact:
/// `static BLOB: &Aligned<[u8]> = &Aligned(*include_bytes!("cascade.snn"));`
#[repr(C, align(4))]
pub struct Aligned<T: ?Sized>(pub T);

/// FNV-1a, 32-bit.
pub fn checksum(bytes: &[u8]) -> u32 {
    let mut hash: u32 = 0x811c_9dc5;
    for b in bytes {
        hash ^= u32::from(*b);
        hash = hash.wrapping_mul(0x0100_0193);
    }
    hash
}

/// One hidden layer, borrowed from the artifact.
#[derive(Debug, Clone, Copy, Default)]
pub struct Layer<'a> {
    /// Neurons (or ReLU units) in the layer.
    pub neurons: usize,
    /// Sources of its input projection: the network's inputs for the first layer, else the
    /// neurons of the layer below.
    pub fan_in: usize,
    /// `[fan_in][neurons]`.
    pub input_by_source: &'a [f32],
    /// `[neurons][neurons]`, when recurrent.
    pub recurrent_by_source: Option<&'a [f32]>,
    /// Spiking layers only (empty for ReLU).
    pub current_leak: &'a [f32],
    /// Voltage leak β per neuron (after its sigmoid); spiking layers only.
    pub voltage_leak: &'a [f32],
    /// Firing threshold θ per neuron (after its relu); spiking layers only.
    pub threshold: &'a [f32],
    /// Fixed-point networks only.
    pub fixed: FixedLayer<'a>,
}

/// One network, borrowed from the artifact.
#[derive(Debug, Clone, Copy)]
pub struct Network<'a> {
    /// Neuron kind and number format: which runtime runs it.
    pub kind: NeuronKind,
    input_channels: [Channel; MAX_IO],
    input_count: usize,
    output_channels: [Channel; MAX_IO],
    output_count: usize,
    /// `c_x` per input: the network reads `x·c_x` of each physical input.
    pub input_scale: &'a [f32],
    /// `c_y` per output: the physical output is the network's `y / c_y`.
    pub output_scale: &'a [f32],
    layers: [Layer<'a>; MAX_LAYERS],
    layer_count: usize,
    /// `[last neurons][outputs]` (`f32` networks).
    pub readout_by_source: &'a [f32],
    /// Fixed-point networks only.
    pub fixed: FixedNetwork<'a>,
}

impl<'a> Network<'a> {
    /// The hidden layers, first to last.
    pub fn layers(&self) -> &[Layer<'a>] {
        &self.layers[..self.layer_count]
    }

    /// Number of inputs it reads.
    pub fn inputs(&self) -> usize {
        self.input_count
    }

    /// Number of outputs it writes.
    pub fn outputs(&self) -> usize {
        self.output_count
    }

    /// What it reads, in input order.
    pub fn input_channels(&self) -> &[Channel] {
        &self.input_channels[..self.input_count]
    }

    /// What it writes, in output order.
    pub fn output_channels(&self) -> &[Channel] {
        &self.output_channels[..self.output_count]
    }

    /// Hidden neurons over all layers.
    pub fn hidden_neurons(&self) -> usize {
        self.layers().iter().map(|l| l.neurons).sum()
    }

    /// The output index of `channel`, if it writes it.
    pub fn output_index(&self, channel: Channel) -> Option<usize> {
        self.output_channels().iter().position(|c| *c == channel)
    }
}

/// A parsed artifact: the onboard configuration and one or two networks.
#[derive(Debug, Clone, Copy)]
pub struct Artifact<'a> {
    onboard: OnboardConfig,
    networks: [Option<Network<'a>>; 2],
}

impl<'a> Artifact<'a> {
    /// Checks and reads an artifact in place. Fails on anything short of a well-formed,
    /// uncorrupted artifact of this version with finite values.
    pub fn parse(bytes: &'a [u8]) -> Result<Artifact<'a>, ArtifactError> {
        if bytes.as_ptr().align_offset(4) != 0 {
            return Err(ArtifactError::Misaligned);
        }
        if bytes.len() < 24 || !bytes.len().is_multiple_of(4) {
            return Err(ArtifactError::Truncated);
        }
        let words: &[u32] = bytemuck::try_cast_slice(bytes).map_err(|_| ArtifactError::Misaligned)?;
        if bytes[..8] != MAGIC {
            return Err(ArtifactError::BadMagic);
        }
        let word = |i: usize| words[i];
        if word(2) != VERSION {
            return Err(ArtifactError::UnsupportedVersion(word(2)));
        }
        let length = word(3) as usize;
        if length > words.len() || length < 6 {
            return Err(ArtifactError::Truncated);
        }
        let words = &words[..length];
        if checksum(&bytes[..(length - 1) * 4]) != words[length - 1] {
            return Err(ArtifactError::Corrupted);
        }
        let count = word(4) as usize;
        let header = 6 + count;
        if !(1..=2).contains(&count) || header >= length {
            return Err(ArtifactError::Malformed("network count"));
        }
        // The sections lie back to back after the header and end at the checksum.
        let body = &words[..length - 1];
        if word(5) as usize != header {
            return Err(ArtifactError::Malformed("onboard section offset"));
        }
        let mut at = header;
        let section = take(body, &mut at, ONBOARD_WORDS, "onboard section")?;
        let section = section.try_into().map_err(|_| ArtifactError::Truncated)?;
        let onboard = OnboardConfig::from_words(section).map_err(ArtifactError::InvalidOnboard)?;
        let mut networks = [None, None];
        for (n, slot) in networks.iter_mut().enumerate().take(count) {
            if word(6 + n) as usize != at {
                return Err(ArtifactError::Malformed("network section offset (sections must be contiguous)"));
            }
            let network;
            (network, at) = parse_network(body, at)?;
            *slot = Some(network);
        }
        if at != length - 1 {
            return Err(ArtifactError::Malformed("length (words after the last section)"));
        }
        Ok(Artifact { onboard, networks })
    }

    /// The onboard configuration.
    pub fn onboard(&self) -> &OnboardConfig {
        &self.onboard
    }

    /// The estimator (first network).
    pub fn estimator(&self) -> Option<Network<'a>> {
        self.networks[0]
    }

    /// The controller (second network), if the artifact has one.
    pub fn controller(&self) -> Option<Network<'a>> {
        self.networks[1]
    }
}

/// Reads `count` words from `words` at `*at`, advancing it.
fn take<'a>(words: &'a [u32], at: &mut usize, count: usize, field: &'static str) -> Result<&'a [u32], ArtifactError> {
    let end = at.checked_add(count).ok_or(ArtifactError::Malformed(field))?;
    let slice = words.get(*at..end).ok_or(ArtifactError::Truncated)?;
    *at = end;
    Ok(slice)
}

fn take_f32<'a>(
    words: &'a [u32],
    at: &mut usize,
    count: usize,
    field: &'static str,
) -> Result<&'a [f32], ArtifactError> {
    let raw = take(words, at, count, field)?;
    let values: &[f32] = bytemuck::cast_slice(raw);
    if values.iter().all(|v| v.is_finite()) { Ok(values) } else { Err(ArtifactError::NonFinite) }
}

/// Decodes `codes` into `channels`.
fn decode_channels(codes: &[u32], channels: &mut [Channel; MAX_IO]) -> Result<(), ArtifactError> {
    for (slot, code) in channels.iter_mut().zip(codes) {
        *slot = Channel::from_code(*code).ok_or(ArtifactError::UnknownChannel(*code))?;
    }
    Ok(())
}

fn take_i32<'a>(
    words: &'a [u32],
    at: &mut usize,
    count: usize,
    field: &'static str,
    valid: impl Fn(i32) -> bool,
) -> Result<&'a [i32], ArtifactError> {
    let values: &[i32] = bytemuck::cast_slice(take(words, at, count, field)?);
    if values.iter().all(|v| valid(*v)) { Ok(values) } else { Err(ArtifactError::Malformed(field)) }
}

/// Reads `count` packed fixed-point weights of `bits` (16 or 8) and their zero padding.
fn take_weights<'a>(
    words: &'a [u32],
    at: &mut usize,
    bits: u32,
    count: usize,
    field: &'static str,
) -> Result<Weights<'a>, ArtifactError> {
    let per_word = (32 / bits) as usize;
    let raw = take(words, at, count.div_ceil(per_word), field)?;
    let padding_is_zero = |padding: &[u8]| padding.iter().all(|b| *b == 0);
    let bytes: &[u8] = bytemuck::cast_slice(raw);
    let used = count * (bits as usize / 8);
    if !padding_is_zero(&bytes[used..]) {
        return Err(ArtifactError::Malformed(field));
    }
    Ok(if bits == 16 {
        Weights::I16(&bytemuck::cast_slice::<u32, i16>(raw)[..count])
    } else {
        Weights::I8(&bytemuck::cast_slice::<u32, i8>(raw)[..count])
    })
}

/// Reads a packed fixed-point matrix whose shift (the word at `shift`) may be at most
/// `max_shift`.
fn take_matrix<'a>(
    words: &'a [u32],
    at: &mut usize,
    bits: u32,
    count: usize,
    shift: u32,
    max_shift: u32,
    field: &'static str,
) -> Result<FixedMatrix<'a>, ArtifactError> {
    if shift > max_shift {
        return Err(ArtifactError::Malformed(field));
    }
    Ok(FixedMatrix { by_source: take_weights(words, at, bits, count, field)?, shift })
}

/// Reads the network section at `offset`; returns it and where it ends.
fn parse_network(words: &[u32], offset: usize) -> Result<(Network<'_>, usize), ArtifactError> {
    let mut at = offset;
    let header = take(words, &mut at, 4, "network header")?;
    let kind = match header[0] {
        1 => NeuronKind::Spiking,
        2 => NeuronKind::Relu,
        3 => NeuronKind::FixedSpiking,
        _ => return Err(ArtifactError::Malformed("network kind")),
    };
    let (inputs, outputs, layer_count) = (header[1] as usize, header[2] as usize, header[3] as usize);
    if inputs == 0 || inputs > MAX_IO {
        return Err(ArtifactError::Malformed("inputs"));
    }
    if outputs == 0 || outputs > MAX_IO {
        return Err(ArtifactError::Malformed("outputs"));
    }
    if layer_count == 0 || layer_count > MAX_LAYERS {
        return Err(ArtifactError::Malformed("layer count"));
    }
    let (mut input_channels, mut output_channels) = ([Channel::GyroX; MAX_IO], [Channel::GyroX; MAX_IO]);
    decode_channels(take(words, &mut at, inputs, "input channels")?, &mut input_channels)?;
    decode_channels(take(words, &mut at, outputs, "output channels")?, &mut output_channels)?;
    let shapes = take(words, &mut at, 2 * layer_count, "layer sizes")?;
    let fixed_kind = kind == NeuronKind::FixedSpiking;
    let mut fixed = FixedNetwork::default();
    let mut readout_shift = 0;
    if fixed_kind {
        let format = take(words, &mut at, 4, "fixed-point format")?;
        if !matches!(format[0], 8 | 16) {
            return Err(ArtifactError::Malformed("weight bits"));
        }
        if format[1] > MAX_FRAC_BITS || format[2] > MAX_FRAC_BITS {
            return Err(ArtifactError::Malformed("fraction bits"));
        }
        (fixed.weight_bits, fixed.input_frac_bits, fixed.readout_frac_bits) = (format[0], format[1], format[2]);
        readout_shift = format[3];
    }
    let bits = fixed.weight_bits;
    let input_scale = take_f32(words, &mut at, inputs, "input scale")?;
    let output_scale = take_f32(words, &mut at, outputs, "output scale")?;
    let mut layers = [Layer::default(); MAX_LAYERS];
    let mut fan_in = inputs;
    for (index, (layer, shape)) in layers.iter_mut().zip(shapes.chunks(2)).enumerate() {
        let neurons = shape[0] as usize;
        if neurons == 0 || neurons > 4096 {
            return Err(ArtifactError::Malformed("neurons"));
        }
        let recurrent = match shape[1] {
            0 => false,
            1 => true,
            _ => return Err(ArtifactError::Malformed("recurrent flag")),
        };
        layer.neurons = neurons;
        layer.fan_in = fan_in;
        if fixed_kind {
            let shifts = take(words, &mut at, 3, "layer shifts")?;
            // The first layer's input shift is a right shift of an `i32` sum; every other
            // shift a left shift of a spike-driven weight.
            let input_max = if index == 0 { 31 } else { MAX_WEIGHT_SHIFT };
            let f = &mut layer.fixed;
            f.state_frac_bits = shifts[2] as i32;
            if f.state_frac_bits.unsigned_abs() > 62 {
                return Err(ArtifactError::Malformed("state fraction bits"));
            }
            f.input = take_matrix(words, &mut at, bits, fan_in * neurons, shifts[0], input_max, "input weights")?;
            f.recurrent = if recurrent {
                let count = neurons * neurons;
                Some(take_matrix(words, &mut at, bits, count, shifts[1], MAX_WEIGHT_SHIFT, "recurrent weights")?)
            } else {
                None
            };
            let leak = |q: i32| q >= 0;
            f.current_leak = take_i32(words, &mut at, neurons, "current leak", leak)?;
            f.voltage_leak = take_i32(words, &mut at, neurons, "voltage leak", leak)?;
            f.threshold = take_i32(words, &mut at, neurons, "threshold", |q| q >= 0)?;
        } else {
            layer.input_by_source = take_f32(words, &mut at, fan_in * neurons, "input weights")?;
            layer.recurrent_by_source =
                if recurrent { Some(take_f32(words, &mut at, neurons * neurons, "recurrent weights")?) } else { None };
            if kind == NeuronKind::Spiking {
                layer.current_leak = take_f32(words, &mut at, neurons, "current leak")?;
                layer.voltage_leak = take_f32(words, &mut at, neurons, "voltage leak")?;
                layer.threshold = take_f32(words, &mut at, neurons, "threshold")?;
            }
        }
        fan_in = neurons;
    }
    let readout_by_source = if fixed_kind {
        fixed.readout =
            take_matrix(words, &mut at, bits, fan_in * outputs, readout_shift, MAX_WEIGHT_SHIFT, "readout")?;
        &[][..]
    } else {
        take_f32(words, &mut at, fan_in * outputs, "readout")?
    };
    let network = Network {
        kind,
        input_channels,
        input_count: inputs,
        output_channels,
        output_count: outputs,
        input_scale,
        output_scale,
        layers,
        layer_count,
        readout_by_source,
        fixed,
    };
    Ok((network, at))
}

/// One hidden layer of a network to write (see the module docs for the layout).
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq)]
pub struct LayerSpec {
    /// Neurons (or ReLU units) in the layer.
    pub neurons: usize,
    /// `[fan_in][neurons]`.
    pub input_by_source: alloc::vec::Vec<f32>,
    /// `[neurons][neurons]`.
    pub recurrent_by_source: Option<alloc::vec::Vec<f32>>,
    /// Spiking layers: after the sigmoid / relu. Empty for ReLU layers.
    pub current_leak: alloc::vec::Vec<f32>,
    /// Voltage leak β per neuron (spiking layers; empty for ReLU).
    pub voltage_leak: alloc::vec::Vec<f32>,
    /// Firing threshold θ per neuron (spiking layers; empty for ReLU).
    pub threshold: alloc::vec::Vec<f32>,
}

/// A network to write.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkSpec {
    /// [`NeuronKind::Spiking`] or [`NeuronKind::Relu`] (fixed point: [`FixedNetworkSpec`]).
    pub kind: NeuronKind,
    /// What it reads, in input order.
    pub input_channels: alloc::vec::Vec<Channel>,
    /// What it writes, in output order.
    pub output_channels: alloc::vec::Vec<Channel>,
    /// `c_x` per input.
    pub input_scale: alloc::vec::Vec<f32>,
    /// `c_y` per output.
    pub output_scale: alloc::vec::Vec<f32>,
    /// The hidden layers, first to last.
    pub layers: alloc::vec::Vec<LayerSpec>,
    /// `[last neurons][outputs]`.
    pub readout_by_source: alloc::vec::Vec<f32>,
}

#[cfg(feature = "alloc")]
impl From<&Network<'_>> for NetworkSpec {
    /// The network as written, to write again (changed or not).
    fn from(network: &Network<'_>) -> Self {
        NetworkSpec {
            kind: network.kind,
            input_channels: network.input_channels().to_vec(),
            output_channels: network.output_channels().to_vec(),
            input_scale: network.input_scale.to_vec(),
            output_scale: network.output_scale.to_vec(),
            layers: network
                .layers()
                .iter()
                .map(|l| LayerSpec {
                    neurons: l.neurons,
                    input_by_source: l.input_by_source.to_vec(),
                    recurrent_by_source: l.recurrent_by_source.map(<[f32]>::to_vec),
                    current_leak: l.current_leak.to_vec(),
                    voltage_leak: l.voltage_leak.to_vec(),
                    threshold: l.threshold.to_vec(),
                })
                .collect(),
            readout_by_source: network.readout_by_source.to_vec(),
        }
    }
}

/// Fixed-point weights to write.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WeightsSpec {
    /// 16-bit weights.
    I16(alloc::vec::Vec<i16>),
    /// 8-bit weights.
    I8(alloc::vec::Vec<i8>),
}

#[cfg(feature = "alloc")]
impl WeightsSpec {
    /// The weight width, bits (16 or 8).
    pub fn bits(&self) -> u32 {
        match self {
            WeightsSpec::I16(_) => 16,
            WeightsSpec::I8(_) => 8,
        }
    }

    /// Little-endian, zero-padded to whole words.
    fn words(&self) -> alloc::vec::Vec<u32> {
        let mut bytes: alloc::vec::Vec<u8> = match self {
            WeightsSpec::I16(w) => w.iter().flat_map(|v| v.to_le_bytes()).collect(),
            WeightsSpec::I8(w) => w.iter().map(|v| v.to_le_bytes()[0]).collect(),
        };
        bytes.resize(bytes.len().div_ceil(4) * 4, 0);
        bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
    }
}

#[cfg(feature = "alloc")]
impl From<Weights<'_>> for WeightsSpec {
    fn from(weights: Weights<'_>) -> Self {
        match weights {
            Weights::I16(w) => WeightsSpec::I16(w.to_vec()),
            Weights::I8(w) => WeightsSpec::I8(w.to_vec()),
        }
    }
}

/// A fixed-point matrix to write.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FixedMatrixSpec {
    /// The weights, row by source.
    pub by_source: WeightsSpec,
    /// The matrix's shift, bits (as [`FixedMatrix::shift`]).
    pub shift: u32,
}

#[cfg(feature = "alloc")]
impl From<&FixedMatrix<'_>> for FixedMatrixSpec {
    fn from(matrix: &FixedMatrix<'_>) -> Self {
        FixedMatrixSpec { by_source: matrix.by_source.into(), shift: matrix.shift }
    }
}

/// One hidden layer of a fixed-point network to write.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FixedLayerSpec {
    /// Neurons in the layer.
    pub neurons: usize,
    /// Fraction bits `F` of the layer's state unit `2^-F`.
    pub state_frac_bits: i32,
    /// Input weights, `[fan_in][neurons]`.
    pub input: FixedMatrixSpec,
    /// Recurrent weights, `[neurons][neurons]`, when recurrent.
    pub recurrent: Option<FixedMatrixSpec>,
    /// Current leak `α·2³¹` per neuron, Q31.
    pub current_leak: alloc::vec::Vec<i32>,
    /// Voltage leak `β·2³¹` per neuron, Q31.
    pub voltage_leak: alloc::vec::Vec<i32>,
    /// Firing threshold per neuron, in the state unit.
    pub threshold: alloc::vec::Vec<i32>,
}

/// A fixed-point spiking network to write (every matrix of one weight width).
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq)]
pub struct FixedNetworkSpec {
    /// What it reads, in input order.
    pub input_channels: alloc::vec::Vec<Channel>,
    /// What it writes, in output order.
    pub output_channels: alloc::vec::Vec<Channel>,
    /// `c_x` per input.
    pub input_scale: alloc::vec::Vec<f32>,
    /// `c_y` per output.
    pub output_scale: alloc::vec::Vec<f32>,
    /// Fraction bits `G` of a quantised input: `x_q = round(x·c_x·2^G)`.
    pub input_frac_bits: u32,
    /// Fraction bits `R` of the readout: a scaled output is `y_q · 2^-R`.
    pub readout_frac_bits: u32,
    /// The hidden layers, first to last.
    pub layers: alloc::vec::Vec<FixedLayerSpec>,
    /// Readout weights, `[last neurons][outputs]`.
    pub readout: FixedMatrixSpec,
}

#[cfg(feature = "alloc")]
impl FixedNetworkSpec {
    /// The fixed-point network of a parsed artifact, to write again; `None` for an `f32` one.
    pub fn of(network: &Network<'_>) -> Option<Self> {
        (network.kind == NeuronKind::FixedSpiking).then(|| FixedNetworkSpec {
            input_channels: network.input_channels().to_vec(),
            output_channels: network.output_channels().to_vec(),
            input_scale: network.input_scale.to_vec(),
            output_scale: network.output_scale.to_vec(),
            input_frac_bits: network.fixed.input_frac_bits,
            readout_frac_bits: network.fixed.readout_frac_bits,
            layers: network
                .layers()
                .iter()
                .map(|l| FixedLayerSpec {
                    neurons: l.neurons,
                    state_frac_bits: l.fixed.state_frac_bits,
                    input: (&l.fixed.input).into(),
                    recurrent: l.fixed.recurrent.as_ref().map(FixedMatrixSpec::from),
                    current_leak: l.fixed.current_leak.to_vec(),
                    voltage_leak: l.fixed.voltage_leak.to_vec(),
                    threshold: l.fixed.threshold.to_vec(),
                })
                .collect(),
            readout: (&network.fixed.readout).into(),
        })
    }
}

/// A network section [`build`] can write.
#[cfg(feature = "alloc")]
pub trait SectionSpec {
    /// The section's words (module docs).
    fn section_words(&self) -> alloc::vec::Vec<u32>;
}

/// The words every network section starts with: kind, sizes, channels, layer shapes.
#[cfg(feature = "alloc")]
fn section_header(
    kind: NeuronKind,
    inputs: &[Channel],
    outputs: &[Channel],
    shapes: impl ExactSizeIterator<Item = (usize, bool)>,
) -> alloc::vec::Vec<u32> {
    let mut w = alloc::vec![kind as u32, inputs.len() as u32, outputs.len() as u32, shapes.len() as u32];
    w.extend(inputs.iter().map(|c| *c as u32));
    w.extend(outputs.iter().map(|c| *c as u32));
    for (neurons, recurrent) in shapes {
        w.extend([neurons as u32, u32::from(recurrent)]);
    }
    w
}

#[cfg(feature = "alloc")]
impl SectionSpec for NetworkSpec {
    fn section_words(&self) -> alloc::vec::Vec<u32> {
        let shapes = self.layers.iter().map(|l| (l.neurons, l.recurrent_by_source.is_some()));
        let mut w = section_header(self.kind, &self.input_channels, &self.output_channels, shapes);
        let mut floats = |values: &[f32]| w.extend(values.iter().map(|v| v.to_bits()));
        floats(&self.input_scale);
        floats(&self.output_scale);
        for layer in &self.layers {
            floats(&layer.input_by_source);
            if let Some(r) = &layer.recurrent_by_source {
                floats(r);
            }
            if self.kind == NeuronKind::Spiking {
                floats(&layer.current_leak);
                floats(&layer.voltage_leak);
                floats(&layer.threshold);
            }
        }
        floats(&self.readout_by_source);
        w
    }
}

#[cfg(feature = "alloc")]
impl SectionSpec for FixedNetworkSpec {
    fn section_words(&self) -> alloc::vec::Vec<u32> {
        let shapes = self.layers.iter().map(|l| (l.neurons, l.recurrent.is_some()));
        let kind = NeuronKind::FixedSpiking;
        let mut w = section_header(kind, &self.input_channels, &self.output_channels, shapes);
        w.extend([self.readout.by_source.bits(), self.input_frac_bits, self.readout_frac_bits, self.readout.shift]);
        w.extend(self.input_scale.iter().chain(&self.output_scale).map(|v| v.to_bits()));
        let integers = |w: &mut alloc::vec::Vec<u32>, values: &[i32]| w.extend(values.iter().map(|v| *v as u32));
        for layer in &self.layers {
            let recurrent_shift = layer.recurrent.as_ref().map_or(0, |r| r.shift);
            w.extend([layer.input.shift, recurrent_shift, layer.state_frac_bits as u32]);
            w.extend(layer.input.by_source.words());
            if let Some(r) = &layer.recurrent {
                w.extend(r.by_source.words());
            }
            integers(&mut w, &layer.current_leak);
            integers(&mut w, &layer.voltage_leak);
            integers(&mut w, &layer.threshold);
        }
        w.extend(self.readout.by_source.words());
        w
    }
}

/// Writes an artifact of the onboard configuration and one or two networks (estimator
/// first); [`Artifact::parse`] reads it.
///
/// A one-unit ReLU estimator written, read back (through [`ArtifactBuf`], which aligns the
/// bytes as firmware's `include_bytes!` in [`Aligned`] would) and run:
///
/// ```rust
/// use snn_infer::artifact::{build, ArtifactBuf, LayerSpec, NetworkSpec, NeuronKind, MAX_IO};
/// use snn_infer::channel::Channel;
/// use snn_infer::cpg::CpgConfig;
/// use snn_infer::failsafe::FailsafeConfig;
/// use snn_infer::gyro_bias::GyroBiasConfig;
/// use snn_infer::mounting::Mounting;
/// use snn_infer::onboard::OnboardConfig;
/// use snn_infer::pwm::{ServoConfig, ServoPair};
/// use snn_infer::runtime::{AnnArrays, DenseAnn, NetworkRuntime};
///
/// let servo = ServoConfig {
///     center_us: 1500.0,
///     us_per_deg: 10.0,
///     trim_deg: 0.0,
///     stroke_step_deg: 1.0,
///     min_us: 1000.0,
///     max_us: 2000.0,
/// };
/// let onboard = OnboardConfig {
///     sample_rate_hz: 100.0,
///     mounting: Mounting::IDENTITY,
///     gyro_bias: GyroBiasConfig { startup_samples: 100, max_rate_dps: 5.0 },
///     cpg: CpgConfig { amplitude_deg: 60.0, frequency_hz: 3.25, initial_phase_rad: 0.0 },
///     servos: ServoPair { left: servo, right: ServoConfig { us_per_deg: -10.0, ..servo } },
///     failsafe: FailsafeConfig::default(),
/// };
/// // roll = 0.5 · relu(2 · (1 · gyro_x)) / 1.
/// let estimator = NetworkSpec {
///     kind: NeuronKind::Relu,
///     input_channels: vec![Channel::GyroX],
///     output_channels: vec![Channel::Roll],
///     input_scale: vec![1.0],
///     output_scale: vec![1.0],
///     layers: vec![LayerSpec {
///         neurons: 1,
///         input_by_source: vec![2.0],
///         recurrent_by_source: None,
///         current_leak: vec![],
///         voltage_leak: vec![],
///         threshold: vec![],
///     }],
///     readout_by_source: vec![0.5],
/// };
/// let buffer = ArtifactBuf::new(&build(&onboard, &[estimator]));
/// let artifact = buffer.parse().unwrap();
/// assert_eq!(*artifact.onboard(), onboard);
/// assert!(artifact.controller().is_none());
/// let network = artifact.estimator().unwrap();
/// assert_eq!(network.input_channels(), &[Channel::GyroX]);
///
/// let mut runtime = DenseAnn::new(network, AnnArrays::<1>::new()).unwrap();
/// let (mut input, mut output) = ([0.0; MAX_IO], [0.0; MAX_IO]);
/// input[0] = 3.0;
/// runtime.step(&input, &mut output);
/// assert_eq!(output[0], 3.0);
/// input[0] = -3.0; // below the ReLU's knee
/// runtime.step(&input, &mut output);
/// assert_eq!(output[0], 0.0);
/// ```
#[cfg(feature = "alloc")]
pub fn build<S: SectionSpec>(onboard: &OnboardConfig, networks: &[S]) -> alloc::vec::Vec<u8> {
    use alloc::vec::Vec;
    let mut sections: Vec<Vec<u32>> = alloc::vec![onboard.to_words().to_vec()];
    sections.extend(networks.iter().map(SectionSpec::section_words));
    let header = 6 + networks.len();
    let mut words: Vec<u32> = Vec::new();
    words.extend(bytemuck::cast_slice::<u8, u32>(&MAGIC).iter().copied());
    words.push(VERSION);
    let length = header + sections.iter().map(Vec::len).sum::<usize>() + 1;
    words.push(length as u32);
    words.push(networks.len() as u32);
    let mut offset = header;
    for section in &sections {
        words.push(offset as u32);
        offset += section.len();
    }
    for section in sections {
        words.extend(section);
    }
    let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    let sum = checksum(&bytes);
    bytes.extend(sum.to_le_bytes());
    bytes
}

/// An artifact's bytes in 4-byte aligned memory, as firmware holds an aligned
/// `include_bytes!` (a `Vec<u8>` promises no alignment): host tools parse through it.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArtifactBuf {
    words: alloc::vec::Vec<u32>,
    len: usize,
}

#[cfg(feature = "alloc")]
impl ArtifactBuf {
    /// An aligned copy of exactly `bytes`.
    pub fn new(bytes: &[u8]) -> Self {
        let mut words = alloc::vec![0u32; bytes.len().div_ceil(4)];
        bytemuck::cast_slice_mut::<u32, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        ArtifactBuf { words, len: bytes.len() }
    }

    /// The artifact's bytes, 4-byte aligned.
    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u32, u8>(&self.words)[..self.len]
    }

    /// [`Artifact::parse`] of the bytes.
    pub fn parse(&self) -> Result<Artifact<'_>, ArtifactError> {
        Artifact::parse(self.bytes())
    }
}

#[cfg(test)]
mod tests {
    use alloc::string::ToString;
    use alloc::vec;
    use alloc::vec::Vec;

    use super::*;
    use crate::onboard::tests::airpulse;

    fn spec() -> NetworkSpec {
        NetworkSpec {
            kind: NeuronKind::Spiking,
            input_channels: vec![Channel::RefPitch, Channel::GyroY],
            output_channels: vec![Channel::OffsetPitch],
            input_scale: vec![0.5, 0.25],
            output_scale: vec![2.0],
            layers: vec![LayerSpec {
                neurons: 2,
                input_by_source: vec![1.0, 0.5, -0.25, 0.125],
                recurrent_by_source: Some(vec![0.0, 0.8, 0.1, 0.0]),
                current_leak: vec![0.5, 0.6],
                voltage_leak: vec![0.7, 0.8],
                threshold: vec![1.0, 1.5],
            }],
            readout_by_source: vec![1.0, 3.0],
        }
    }

    fn words() -> Vec<u32> {
        bytemuck::cast_slice(ArtifactBuf::new(&build(&airpulse(), &[spec(), spec()])).bytes()).to_vec()
    }

    /// `words` with its checksum recomputed (so that only the change under test is wrong).
    fn resealed(mut words: Vec<u32>) -> ArtifactBuf {
        let last = words.len() - 1;
        words[last] = checksum(bytemuck::cast_slice(&words[..last]));
        ArtifactBuf::new(bytemuck::cast_slice(&words))
    }

    #[test]
    fn round_trip_keeps_every_value() {
        let buffer = resealed(words());
        let artifact = buffer.parse().unwrap();
        assert_eq!(*artifact.onboard(), airpulse());
        let controller = artifact.controller().unwrap();
        assert_eq!(NetworkSpec::from(&controller), spec());
        assert_eq!(controller.input_channels(), &[Channel::RefPitch, Channel::GyroY]);
        assert_eq!(controller.output_index(Channel::OffsetPitch), Some(0));
    }

    #[test]
    fn unknown_channels_and_overlapping_sections_are_refused() {
        let good = words();
        let first = good[6] as usize; // first network section
        // Channel codes follow the section's 4-word header.
        let mut unknown = good.clone();
        unknown[first + 4] = 99;
        assert_eq!(resealed(unknown).parse().err(), Some(ArtifactError::UnknownChannel(99)));
        // The second network's offset pointing one word into the first.
        let mut overlapping = good.clone();
        overlapping[7] -= 1;
        assert!(matches!(resealed(overlapping).parse().err(), Some(ArtifactError::Malformed(_))));
        // The onboard section not right after the header.
        let mut onboard = good.clone();
        onboard[5] += 1;
        assert!(matches!(resealed(onboard).parse().err(), Some(ArtifactError::Malformed(_))));
        // A stray word between the last section and the checksum.
        let mut padded = good.clone();
        padded.insert(good.len() - 1, 0);
        padded[3] += 1;
        assert_eq!(
            resealed(padded).parse().err(),
            Some(ArtifactError::Malformed("length (words after the last section)"))
        );
        // A bad onboard value.
        let mut onboard_value = good.clone();
        onboard_value[good[5] as usize + 7] = f32::NAN.to_bits(); // CPG frequency
        assert_eq!(resealed(onboard_value).parse().err(), Some(ArtifactError::InvalidOnboard("cpg.frequency_hz")));
    }

    #[test]
    fn an_old_artifact_says_to_re_export() {
        let mut old = words();
        old[2] = 1;
        let error = resealed(old).parse().unwrap_err();
        assert_eq!(error, ArtifactError::UnsupportedVersion(1));
        assert!(error.to_string().contains("re-export it with `snn-train export`"), "{error}");
    }
}
