//! The artifact a trained cascade is exported into: a versioned, checksummed blob of 32-bit
//! little-endian words that firmware embeds with `include_bytes!` and reads in place.
//!
//! Layout (word offsets):
//!
//! ```text
//! 0..2   magic "SNNINFER"            4      network count N (1 or 2: estimator, controller)
//! 2      format version (1)          5..5+N word offset of each network section
//! 3      length in words, checksum included            …      sections
//! last   FNV-1a (32-bit) of every byte before it
//! ```
//!
//! A network section: kind (1 spiking, 2 ReLU), inputs, outputs, layer count L, the input
//! and output channel codes ([`Channel`]), then `(neurons, recurrent)` per layer, then the
//! `f32` data: input scale `c_x`, output scale `c_y`; per layer the input weights by source
//! (`[fan_in][neurons]`, so the weights of one input — one spiking neuron of the layer
//! below — are contiguous), the recurrent weights by source (`[neurons][neurons]`) when
//! recurrent, and for spiking layers the current leak, voltage leak and threshold (already
//! through their sigmoid and relu); last the readout by source (`[neurons][outputs]`).
//! Everything is checked once, at [`Artifact::parse`]; the step path indexes without checks
//! that could fail.

#[cfg(target_endian = "big")]
compile_error!("artifacts are little-endian words read in place: big-endian targets are not supported");

/// Leading bytes of every artifact.
pub const MAGIC: [u8; 8] = *b"SNNINFER";
/// The layout version this runtime reads.
pub const VERSION: u32 = 1;
/// Most hidden layers a network may have.
pub const MAX_LAYERS: usize = 4;

/// Signals a network reads or writes, by code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Channel {
    GyroX = 1,
    GyroY = 2,
    GyroZ = 3,
    AccX = 4,
    AccY = 5,
    AccZ = 6,
    Roll = 7,
    Pitch = 8,
    Yaw = 9,
    YawRate = 10,
    RefPitch = 11,
    RefYaw = 12,
    /// `wrap(reference yaw − yaw)`.
    YawError = 13,
    OffsetPitch = 14,
    OffsetYaw = 15,
    PwmLeft = 16,
    PwmRight = 17,
    /// The yaw rate without the wingbeat's oscillation (yaw change over the last wingbeat).
    YawRateSlow = 18,
}

impl Channel {
    /// The six IMU channels, gyro then accelerometer, x y z.
    pub const IMU: [Channel; 6] =
        [Channel::GyroX, Channel::GyroY, Channel::GyroZ, Channel::AccX, Channel::AccY, Channel::AccZ];

    /// Every channel, in code order.
    pub const ALL: [Channel; 18] = [
        Channel::GyroX,
        Channel::GyroY,
        Channel::GyroZ,
        Channel::AccX,
        Channel::AccY,
        Channel::AccZ,
        Channel::Roll,
        Channel::Pitch,
        Channel::Yaw,
        Channel::YawRate,
        Channel::RefPitch,
        Channel::RefYaw,
        Channel::YawError,
        Channel::OffsetPitch,
        Channel::OffsetYaw,
        Channel::PwmLeft,
        Channel::PwmRight,
        Channel::YawRateSlow,
    ];

    /// The channel of a code.
    pub fn from_code(code: u32) -> Option<Channel> {
        Channel::ALL.iter().copied().find(|c| *c as u32 == code)
    }

    /// The flight-log column (or derived channel) name it stands for.
    pub fn name(self) -> &'static str {
        match self {
            Channel::GyroX => "gyro_x_dps",
            Channel::GyroY => "gyro_y_dps",
            Channel::GyroZ => "gyro_z_dps",
            Channel::AccX => "acc_x_g",
            Channel::AccY => "acc_y_g",
            Channel::AccZ => "acc_z_g",
            Channel::Roll => "roll_deg",
            Channel::Pitch => "pitch_deg",
            Channel::Yaw => "yaw_deg",
            Channel::YawRate => "yaw_rate_target_dps",
            Channel::RefPitch => "ref_pitch_deg",
            Channel::RefYaw => "ref_yaw_deg",
            Channel::YawError => "yaw_error_deg",
            Channel::OffsetPitch => "offset_pitch_deg",
            Channel::OffsetYaw => "offset_yaw_deg",
            Channel::PwmLeft => "pwm_left_us",
            Channel::PwmRight => "pwm_right_us",
            Channel::YawRateSlow => "yaw_rate_slow_dps",
        }
    }

    /// A yaw rate (the cascade integrates it into the yaw).
    pub fn is_yaw_rate(self) -> bool {
        matches!(self, Channel::YawRate | Channel::YawRateSlow)
    }

    /// The channel of a name.
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL.iter().copied().find(|c| c.name() == name)
    }
}

/// Neuron kind of a network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NeuronKind {
    Spiking = 1,
    Relu = 2,
}

/// Why an artifact was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArtifactError {
    /// Shorter than its header or than it says.
    Truncated,
    /// Not 4-byte aligned in memory (embed it with [`Aligned`]).
    Misaligned,
    BadMagic,
    UnsupportedVersion(u32),
    /// The checksum does not match: corrupted.
    Corrupted,
    /// A field holds an impossible value (which field, by name).
    Malformed(&'static str),
    /// A weight or constant is NaN or infinite.
    NonFinite,
    /// The network's size differs from what the runtime was built for.
    SizeMismatch {
        expected: usize,
        found: usize,
    },
}

impl core::fmt::Display for ArtifactError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ArtifactError::Truncated => f.write_str("artifact is truncated"),
            ArtifactError::Misaligned => f.write_str("artifact is not 4-byte aligned in memory"),
            ArtifactError::BadMagic => f.write_str("not an snn-infer artifact (bad magic)"),
            ArtifactError::UnsupportedVersion(v) => {
                write!(f, "artifact format version {v}, this runtime reads {VERSION}")
            }
            ArtifactError::Corrupted => f.write_str("artifact checksum mismatch (corrupted)"),
            ArtifactError::Malformed(field) => write!(f, "artifact field `{field}` is out of range"),
            ArtifactError::NonFinite => f.write_str("artifact holds a NaN or infinite value"),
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
    pub neurons: usize,
    pub fan_in: usize,
    /// `[fan_in][neurons]`.
    pub input_by_source: &'a [f32],
    /// `[neurons][neurons]`, when recurrent.
    pub recurrent_by_source: Option<&'a [f32]>,
    /// Spiking layers only (empty for ReLU).
    pub current_leak: &'a [f32],
    pub voltage_leak: &'a [f32],
    pub threshold: &'a [f32],
}

/// One network, borrowed from the artifact.
#[derive(Debug, Clone, Copy)]
pub struct Network<'a> {
    pub kind: NeuronKind,
    pub input_channels: &'a [u32],
    pub output_channels: &'a [u32],
    pub input_scale: &'a [f32],
    pub output_scale: &'a [f32],
    layers: [Layer<'a>; MAX_LAYERS],
    layer_count: usize,
    /// `[last neurons][outputs]`.
    pub readout_by_source: &'a [f32],
}

impl<'a> Network<'a> {
    /// The hidden layers, first to last.
    pub fn layers(&self) -> &[Layer<'a>] {
        &self.layers[..self.layer_count]
    }

    pub fn inputs(&self) -> usize {
        self.input_channels.len()
    }

    pub fn outputs(&self) -> usize {
        self.output_channels.len()
    }

    /// Hidden neurons over all layers.
    pub fn hidden_neurons(&self) -> usize {
        self.layers().iter().map(|l| l.neurons).sum()
    }

    /// The input channels, decoded (checked at parse).
    pub fn input_channel(&self, index: usize) -> Channel {
        Channel::from_code(self.input_channels[index]).unwrap_or(Channel::GyroX)
    }

    /// The output channels, decoded (checked at parse).
    pub fn output_channel(&self, index: usize) -> Channel {
        Channel::from_code(self.output_channels[index]).unwrap_or(Channel::GyroX)
    }
}

/// A parsed artifact: one or two networks.
#[derive(Debug, Clone, Copy)]
pub struct Artifact<'a> {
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
        if !(1..=2).contains(&count) || 5 + count >= length {
            return Err(ArtifactError::Malformed("network count"));
        }
        let mut networks = [None, None];
        for (n, slot) in networks.iter_mut().enumerate().take(count) {
            let offset = word(5 + n) as usize;
            *slot = Some(parse_network(&words[..length - 1], offset)?);
        }
        Ok(Artifact { networks })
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

fn parse_network(words: &[u32], offset: usize) -> Result<Network<'_>, ArtifactError> {
    let mut at = offset;
    let header = take(words, &mut at, 4, "network header")?;
    let kind = match header[0] {
        1 => NeuronKind::Spiking,
        2 => NeuronKind::Relu,
        _ => return Err(ArtifactError::Malformed("network kind")),
    };
    let (inputs, outputs, layer_count) = (header[1] as usize, header[2] as usize, header[3] as usize);
    if inputs == 0 || inputs > 64 {
        return Err(ArtifactError::Malformed("inputs"));
    }
    if outputs == 0 || outputs > 64 {
        return Err(ArtifactError::Malformed("outputs"));
    }
    if layer_count == 0 || layer_count > MAX_LAYERS {
        return Err(ArtifactError::Malformed("layer count"));
    }
    let input_channels = take(words, &mut at, inputs, "input channels")?;
    let output_channels = take(words, &mut at, outputs, "output channels")?;
    if !input_channels.iter().chain(output_channels).all(|c| Channel::from_code(*c).is_some()) {
        return Err(ArtifactError::Malformed("channel code"));
    }
    let shapes = take(words, &mut at, 2 * layer_count, "layer sizes")?;
    let input_scale = take_f32(words, &mut at, inputs, "input scale")?;
    let output_scale = take_f32(words, &mut at, outputs, "output scale")?;
    let mut layers = [Layer::default(); MAX_LAYERS];
    let mut fan_in = inputs;
    for (layer, shape) in layers.iter_mut().zip(shapes.chunks(2)) {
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
        layer.input_by_source = take_f32(words, &mut at, fan_in * neurons, "input weights")?;
        layer.recurrent_by_source =
            if recurrent { Some(take_f32(words, &mut at, neurons * neurons, "recurrent weights")?) } else { None };
        if kind == NeuronKind::Spiking {
            layer.current_leak = take_f32(words, &mut at, neurons, "current leak")?;
            layer.voltage_leak = take_f32(words, &mut at, neurons, "voltage leak")?;
            layer.threshold = take_f32(words, &mut at, neurons, "threshold")?;
        }
        fan_in = neurons;
    }
    let readout_by_source = take_f32(words, &mut at, fan_in * outputs, "readout")?;
    Ok(Network {
        kind,
        input_channels,
        output_channels,
        input_scale,
        output_scale,
        layers,
        layer_count,
        readout_by_source,
    })
}

/// One hidden layer of a network to write (see the module docs for the layout).
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq)]
pub struct LayerSpec {
    pub neurons: usize,
    /// `[fan_in][neurons]`.
    pub input_by_source: alloc::vec::Vec<f32>,
    /// `[neurons][neurons]`.
    pub recurrent_by_source: Option<alloc::vec::Vec<f32>>,
    /// Spiking layers: after the sigmoid / relu. Empty for ReLU layers.
    pub current_leak: alloc::vec::Vec<f32>,
    pub voltage_leak: alloc::vec::Vec<f32>,
    pub threshold: alloc::vec::Vec<f32>,
}

/// A network to write.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkSpec {
    pub kind: NeuronKind,
    pub input_channels: alloc::vec::Vec<Channel>,
    pub output_channels: alloc::vec::Vec<Channel>,
    pub input_scale: alloc::vec::Vec<f32>,
    pub output_scale: alloc::vec::Vec<f32>,
    pub layers: alloc::vec::Vec<LayerSpec>,
    /// `[last neurons][outputs]`.
    pub readout_by_source: alloc::vec::Vec<f32>,
}

#[cfg(feature = "alloc")]
impl From<&Network<'_>> for NetworkSpec {
    /// The network as written, to write again (changed or not).
    fn from(network: &Network<'_>) -> Self {
        let channels = |codes: &[u32]| codes.iter().filter_map(|c| Channel::from_code(*c)).collect();
        NetworkSpec {
            kind: network.kind,
            input_channels: channels(network.input_channels),
            output_channels: channels(network.output_channels),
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

/// Writes an artifact of one or two networks (estimator first); [`Artifact::parse`] reads it.
#[cfg(feature = "alloc")]
pub fn build(networks: &[NetworkSpec]) -> alloc::vec::Vec<u8> {
    use alloc::vec::Vec;
    let mut sections: Vec<Vec<u32>> = Vec::new();
    for network in networks {
        let mut w: Vec<u32> = Vec::new();
        w.extend([network.kind as u32, network.input_channels.len() as u32, network.output_channels.len() as u32]);
        w.push(network.layers.len() as u32);
        w.extend(network.input_channels.iter().map(|c| *c as u32));
        w.extend(network.output_channels.iter().map(|c| *c as u32));
        for layer in &network.layers {
            w.extend([layer.neurons as u32, u32::from(layer.recurrent_by_source.is_some())]);
        }
        let mut floats = |values: &[f32]| w.extend(values.iter().map(|v| v.to_bits()));
        floats(&network.input_scale);
        floats(&network.output_scale);
        for layer in &network.layers {
            floats(&layer.input_by_source);
            if let Some(r) = &layer.recurrent_by_source {
                floats(r);
            }
            if network.kind == NeuronKind::Spiking {
                floats(&layer.current_leak);
                floats(&layer.voltage_leak);
                floats(&layer.threshold);
            }
        }
        floats(&network.readout_by_source);
        sections.push(w);
    }
    let header = 5 + networks.len();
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
