//! The model description in one place: [`ModelConfig`], what the engine builds
//! a [`crate::nn::Model`] from (and what every model file records as JSON), and
//! [`Arch`], the `[model]` table of a training config, which names the same
//! network without the input and output widths (they follow from the data).
//!
//! One default, the paper's CNN-BiLSTM ([`Arch::default`]; [`ModelConfig::default`]
//! is it over 12 inputs); one validation ([`ModelConfig::validate`], which a
//! training config runs on its `[model]` table too); one path from the table to
//! the layers: `[model]` (TOML) -> [`Arch`] -> [`Arch::for_data`]
//! -> [`ModelConfig`] -> the layers ([`crate::nn::Model::zeroed`]). The head,
//! and for the kinematic one its robot and target scale taken from the data
//! ([`HeadData`]), is chosen in [`Arch::for_data`].

use super::kinematic::KinematicParams;
use crate::data::dataset::{Preprocess, OUTPUTS};
use serde::{Deserialize, Serialize};

/// One `Conv1D -> BatchNorm -> ReLU` block.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvBlock {
    /// Conv1D output channels.
    pub filters: usize,
    /// Kernel width K (odd, "same" padding K/2).
    pub kernel: usize,
}

/// The paper's conv block: 36 filters of width 5.
pub(crate) const PAPER_BLOCK: ConvBlock = ConvBlock {
    filters: 36,
    kernel: 5,
};

impl ConvBlock {
    /// `n` identical blocks.
    pub fn repeat(n: usize, filters: usize, kernel: usize) -> Vec<ConvBlock> {
        vec![ConvBlock { filters, kernel }; n]
    }
}

/// Which recurrent layer, with PyTorch's semantics (`nn.LSTM`, `nn.GRU`,
/// `nn.RNN(nonlinearity="tanh")`, `batch_first=True`, zero initial state).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RecurrentKind {
    /// Gates i, f, g, o.
    Lstm,
    /// Gates r, z, n.
    Gru,
    /// Elman RNN, tanh.
    Rnn,
}

impl RecurrentKind {
    /// Every kind, in the order the docs list them.
    pub const ALL: [RecurrentKind; 3] =
        [RecurrentKind::Lstm, RecurrentKind::Gru, RecurrentKind::Rnn];

    /// The PyTorch module name, which prefixes the tensor names (`lstm.`).
    pub fn module(self) -> &'static str {
        match self {
            RecurrentKind::Lstm => "lstm",
            RecurrentKind::Gru => "gru",
            RecurrentKind::Rnn => "rnn",
        }
    }

    /// Gate blocks per direction: the first dimension of `weight_ih` is
    /// `gates * H` (4 for the LSTM, 3 for the GRU, 1 for the RNN).
    pub fn gates(self) -> usize {
        match self {
            RecurrentKind::Lstm => 4,
            RecurrentKind::Gru => 3,
            RecurrentKind::Rnn => 1,
        }
    }
}

impl core::fmt::Display for RecurrentKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.module())
    }
}

/// A stack of recurrent layers (PyTorch `num_layers`): layer 0 reads the conv
/// blocks' output, layer `k > 0` the `D*H` outputs of layer `k - 1` (both
/// directions side by side, as PyTorch stacks them; no dropout between layers).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recurrent {
    /// The layer kind.
    pub kind: RecurrentKind,
    /// Two directions (output `2H` per step) instead of one.
    pub bidirectional: bool,
    /// Stacked layers (PyTorch `num_layers`).
    pub layers: usize,
    /// Hidden units H per direction.
    pub hidden: usize,
}

impl Recurrent {
    /// The paper's: one bidirectional LSTM layer of `hidden` units per direction.
    pub fn bilstm(hidden: usize) -> Self {
        Recurrent {
            kind: RecurrentKind::Lstm,
            bidirectional: true,
            layers: 1,
            hidden,
        }
    }

    /// Directions D (1 or 2).
    pub fn directions(&self) -> usize {
        if self.bidirectional {
            2
        } else {
            1
        }
    }

    /// Output width per step, `D*H`.
    pub fn out_dim(&self) -> usize {
        self.directions() * self.hidden
    }
}

/// What maps the last FC layer's per-step output to the model's output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeadKind {
    /// The FC output is the prediction (the paper).
    #[default]
    Direct,
    /// The FC output, pooled into a start estimate per sequence and carried
    /// along by the trial's relative encoder angles through the kinematics
    /// (`src/nn/kinematic.rs`); needs [`ModelConfig::kinematic`].
    Kinematic,
}

impl HeadKind {
    /// Channels per step of the side input the head reads (see
    /// [`crate::nn::Model::forward_with_side`]): none for the direct head, the two
    /// relative encoder angles `dq (B, T, 2)` in rad for the kinematic one.
    pub fn side_channels(self) -> usize {
        match self {
            HeadKind::Direct => 0,
            HeadKind::Kinematic => 2,
        }
    }

    /// The config name (`direct`, `kinematic`).
    pub fn name(self) -> &'static str {
        match self {
            HeadKind::Direct => "direct",
            HeadKind::Kinematic => "kinematic",
        }
    }
}

/// The description of a network (see the module docs). `Default` is the
/// paper's CNN-BiLSTM: 69,466 parameters.
///
/// Serialised as JSON into every model file (`model_config` metadata). Files
/// written before the description existed hold the paper-shaped form
/// `{"c_in", "conv_layers", "filters", "kernel", "hidden", "fc", "out"}`, which
/// still reads (as that CNN-BiLSTM).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelConfig {
    /// Input channels (the paper's 12 features).
    pub c_in: usize,
    /// Centred input window per step (odd; 1 = no window layer).
    pub window: usize,
    /// Conv1D -> BatchNorm -> ReLU blocks, in order (may be empty).
    pub conv: Vec<ConvBlock>,
    /// The recurrent stack, or `None` for none (conv blocks straight to the FC).
    pub recurrent: Option<Recurrent>,
    /// Widths of the hidden FC layers (each followed by ReLU); one more FC maps
    /// to `out`. The paper's is `[64]` **(ours)**.
    pub fc: Vec<usize>,
    /// Outputs per time step (x, y).
    pub out: usize,
    /// The head.
    pub head: HeadKind,
    /// The robot and target scale of the kinematic head (`None` for the
    /// direct head; required by the kinematic one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kinematic: Option<KinematicParams>,
}

impl Default for ModelConfig {
    /// The paper's network ([`Arch::default`]) over the paper's features
    /// (12, [`Preprocess::default`]).
    fn default() -> Self {
        Arch::default().describe(Preprocess::default().features.c_in(), OUTPUTS)
    }
}

/// The JSON form of a description.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigRepr {
    c_in: usize,
    #[serde(default = "one")]
    window: usize,
    conv: Vec<ConvBlock>,
    recurrent: Option<Recurrent>,
    fc: Vec<usize>,
    out: usize,
    #[serde(default)]
    head: HeadKind,
    #[serde(default)]
    kinematic: Option<KinematicParams>,
}

fn one() -> usize {
    1
}

/// The form model files had before descriptions: always a CNN-BiLSTM.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LegacyConfig {
    c_in: usize,
    conv_layers: usize,
    filters: usize,
    kernel: usize,
    hidden: usize,
    fc: usize,
    out: usize,
}

impl<'de> Deserialize<'de> for ModelConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = serde_json::Value::deserialize(d)?;
        if v.get("conv_layers").is_some() {
            let l = LegacyConfig::deserialize(v).map_err(D::Error::custom)?;
            return Ok(ModelConfig {
                c_in: l.c_in,
                window: 1,
                conv: ConvBlock::repeat(l.conv_layers, l.filters, l.kernel),
                recurrent: Some(Recurrent::bilstm(l.hidden)),
                fc: vec![l.fc],
                out: l.out,
                head: HeadKind::Direct,
                kinematic: None,
            });
        }
        let r = ConfigRepr::deserialize(v).map_err(D::Error::custom)?;
        Ok(ModelConfig {
            c_in: r.c_in,
            window: r.window,
            conv: r.conv,
            recurrent: r.recurrent,
            fc: r.fc,
            out: r.out,
            head: r.head,
            kinematic: r.kinematic,
        })
    }
}

/// A configuration (a training config file, or a model description) that
/// cannot be used. Every message names the wrong field: training-config keys
/// (`epochs`, `optim.learning_rate`, `model.kernel`), and for a description
/// the `[model]` key it comes from (`kernel`, `hidden`, `fc[1]`, ...).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error(transparent)]
    Io(#[from] crate::fsio::FileError),
    /// The file is not text.
    #[error("{path}: not valid UTF-8")]
    Utf8 { path: String },
    /// Not TOML, an unknown key or a value of the wrong type.
    #[cfg(feature = "full")]
    #[error("{path}")]
    Toml {
        path: String,
        /// Boxed: the parser's error is large, and this enum travels in
        /// every model-loading error.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A value out of its range.
    #[error("{field} {problem}")]
    Invalid { field: String, problem: String },
    /// The sizes overflow the address space.
    #[error("the model's sizes describe more parameters than memory can address")]
    TooLarge,
    /// One of the errors above, in the configuration `path` names.
    #[error("{path}: {error}")]
    In {
        path: String,
        error: Box<ConfigError>,
    },
}

impl ConfigError {
    /// `field` is out of range: `problem` says how.
    pub fn invalid(field: impl Into<String>, problem: impl Into<String>) -> Self {
        ConfigError::Invalid {
            field: field.into(),
            problem: problem.into(),
        }
    }

    /// The error with its field named inside `section` (`model.kernel`).
    pub fn within(self, section: &str) -> Self {
        match self {
            ConfigError::Invalid { field, problem } => ConfigError::Invalid {
                field: format!("{section}.{field}"),
                problem,
            },
            other => other,
        }
    }

    /// The error as found in the configuration `path` names.
    pub fn at(self, path: &str) -> Self {
        ConfigError::In {
            path: path.to_string(),
            error: Box::new(self),
        }
    }
}

impl ModelConfig {
    /// Checks that every size is usable and the head has what it needs. The
    /// fields are named by their `[model]` keys.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let at_least_1 = |field: String| Err(ConfigError::invalid(field, "must be at least 1"));
        for (field, v) in [
            ("c_in", self.c_in),
            ("window", self.window),
            ("out", self.out),
        ] {
            if v == 0 {
                return at_least_1(field.to_string());
            }
        }
        if self.window.is_multiple_of(2) {
            return Err(ConfigError::invalid(
                "window",
                format!("must be odd (centred on its step), got {}", self.window),
            ));
        }
        for (i, c) in self.conv.iter().enumerate() {
            let block = i + 1;
            if c.filters == 0 {
                return at_least_1(format!("filters of conv block {block}"));
            }
            if c.kernel == 0 {
                return at_least_1(format!("kernel of conv block {block}"));
            }
            if c.kernel.is_multiple_of(2) {
                return Err(ConfigError::invalid(
                    format!("kernel of conv block {block}"),
                    format!("must be odd (padding \"same\"), got {}", c.kernel),
                ));
            }
        }
        if let Some(r) = &self.recurrent {
            if r.layers == 0 {
                return at_least_1("layers".into());
            }
            if r.hidden == 0 {
                return at_least_1("hidden".into());
            }
        }
        if let Some(i) = self.fc.iter().position(|&w| w == 0) {
            return at_least_1(format!("fc[{i}]"));
        }
        match (self.head, &self.kinematic) {
            (HeadKind::Kinematic, None) => {
                return Err(ConfigError::invalid(
                    "kinematic",
                    "is missing: the kinematic head needs its robot description",
                ))
            }
            (HeadKind::Kinematic, Some(k)) => {
                if self.out != 2 {
                    return Err(ConfigError::invalid(
                        "out",
                        format!(
                            "must be 2 for the kinematic head, which maps to (X, Y) (got {})",
                            self.out
                        ),
                    ));
                }
                k.validate()
                    .map_err(|reason| ConfigError::invalid("kinematic", reason))?;
            }
            (HeadKind::Direct, Some(_)) => {
                return Err(ConfigError::invalid(
                    "kinematic",
                    "is given (a robot description) but the head is direct",
                ))
            }
            (HeadKind::Direct, None) => {}
        }
        if self.num_values().is_none() {
            return Err(ConfigError::TooLarge);
        }
        Ok(())
    }

    /// Input channels of conv block `i` (the window's output for the first).
    pub(crate) fn conv_in(&self, i: usize) -> usize {
        match i {
            0 => self.c_in * self.window,
            _ => self.conv[i - 1].filters,
        }
    }

    /// Channels per step after the conv blocks (the recurrent stack's input).
    pub(crate) fn trunk_width(&self) -> usize {
        self.conv
            .last()
            .map_or(self.c_in * self.window, |c| c.filters)
    }

    /// Channels per step entering the FC layers.
    pub(crate) fn features_width(&self) -> usize {
        self.recurrent
            .as_ref()
            .map_or(self.trunk_width(), Recurrent::out_dim)
    }

    /// `(in, out)` of every FC layer, `fc1` first; the last maps to `out`.
    pub(crate) fn fc_dims(&self) -> Vec<(usize, usize)> {
        let mut d_in = self.features_width();
        let mut dims = Vec::with_capacity(self.fc.len() + 1);
        for &w in self.fc.iter().chain(core::iter::once(&self.out)) {
            dims.push((d_in, w));
            d_in = w;
        }
        dims
    }

    /// Channels per step of the head's side input (0 unless the head needs one).
    pub fn side_channels(&self) -> usize {
        self.head.side_channels()
    }

    /// Trainable parameters the description implies, or `None` on overflow.
    pub fn num_params(&self) -> Option<usize> {
        // Running mean and variance per BatchNorm channel are state, not parameters.
        let state = self.conv.iter().map(|c| 2 * c.filters).sum::<usize>();
        self.num_values()?.checked_sub(state)
    }

    /// Trainable parameters plus running statistics the description implies,
    /// or `None` on overflow. Closed form in the number of stacked layers, so a
    /// crafted description cannot make this loop long.
    pub(crate) fn num_values(&self) -> Option<usize> {
        let mut n = 0usize;
        for (i, c) in self.conv.iter().enumerate() {
            let cin = self.c_in.checked_mul(self.window)?;
            let cin = if i == 0 {
                cin
            } else {
                self.conv[i - 1].filters
            };
            // Conv weight (F, C, K) and bias, BatchNorm weight, bias, mean, var.
            let block = c
                .filters
                .checked_mul(cin)?
                .checked_mul(c.kernel)?
                .checked_add(c.filters.checked_mul(5)?)?;
            n = n.checked_add(block)?;
        }
        let mut width = match self.conv.last() {
            Some(c) => c.filters,
            None => self.c_in.checked_mul(self.window)?,
        };
        if let Some(r) = &self.recurrent {
            // Per direction: W_ih (G H, C), W_hh (G H, H), two biases (G H).
            let (h, d) = (r.hidden, r.directions());
            let gh = h.checked_mul(r.kind.gates())?;
            let dir = |c_in: usize| gh.checked_mul(c_in.checked_add(h)?.checked_add(2)?);
            let first = dir(width)?.checked_mul(d)?;
            let later = dir(h.checked_mul(d)?)?.checked_mul(d)?;
            n = n
                .checked_add(first)?
                .checked_add(later.checked_mul(r.layers.checked_sub(1)?)?)?;
            width = h.checked_mul(d)?;
        }
        for &w in self.fc.iter().chain(core::iter::once(&self.out)) {
            n = n.checked_add(w.checked_mul(width.checked_add(1)?)?)?;
            width = w;
        }
        Some(n)
    }
}

/// The network, described (the input width follows from the feature set, the
/// output is X, Y): the `[model]` section. `Default` is the paper's CNN-BiLSTM.
/// [`Arch::for_data`] (or [`Arch::describe`]) turns it into the engine's
/// [`ModelConfig`], which the model file records.
///
/// In TOML every key is optional and the conv blocks are either all alike
/// (`conv_layers`, `filters`, `kernel`) or listed (`conv = [{ filters = 36,
/// kernel = 5 }, ...]`); `preset = "<name>"` starts from one of [`PRESETS`]
/// (the other keys then change it); `fc` is one width or a list of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ArchToml", into = "ArchToml")]
pub struct Arch {
    /// Conv1D(kernel, padding same) -> BatchNorm -> ReLU blocks (paper: 2 x 36
    /// filters, kernel 5); empty for none.
    pub conv: Vec<ConvBlock>,
    /// Recurrent layer kind (paper: LSTM), `None` for none (the conv blocks feed
    /// the FC layers step by step).
    pub recurrent: Option<RecurrentKind>,
    /// Two directions (paper: a BiLSTM).
    pub bidirectional: bool,
    /// Stacked recurrent layers (PyTorch `num_layers`; paper: 1).
    pub layers: usize,
    /// Hidden units per direction (paper: 64).
    pub hidden: usize,
    /// Centred input window per step, odd (1 = none; the MLP baseline's 9).
    pub window: usize,
    /// Hidden FC layer widths, each followed by ReLU; one more FC maps to X, Y
    /// **(ours: one of 64)**.
    pub fc: Vec<usize>,
    /// How the last FC's output becomes the prediction (paper: directly).
    pub head: HeadKind,
}

impl Default for Arch {
    fn default() -> Self {
        Arch {
            conv: vec![PAPER_BLOCK; 2],
            recurrent: Some(RecurrentKind::Lstm),
            bidirectional: true,
            layers: 1,
            hidden: 64,
            window: 1,
            fc: vec![64],
            head: HeadKind::Direct,
        }
    }
}

/// The model kinds of the comparison table (Table 3), by their config name:
/// `preset = "<name>"` in `[model]`. Each changes one thing of the paper's
/// CNN-BiLSTM (`cnn-bilstm`), except the MLP.
pub const PRESETS: [&str; 7] = [
    "cnn-bilstm",
    "cnn-bigru",
    "cnn-birnn",
    "cnn-lstm",
    "bilstm",
    "cnn-bilstm-2layer",
    "mlp",
];

impl Arch {
    /// The model kind called `name` (one of [`PRESETS`]):
    /// - `cnn-bilstm`: the paper's network ([`Arch::default`]);
    /// - `cnn-bigru`, `cnn-birnn`: the same with a bidirectional GRU / tanh RNN
    ///   of the same hidden size;
    /// - `cnn-lstm`: one direction only (same hidden size, so half the
    ///   recurrent width: what the reverse direction adds);
    /// - `bilstm`: no conv blocks, the BiLSTM reads the features;
    /// - `cnn-bilstm-2layer`: two stacked BiLSTM layers;
    /// - `mlp`: no conv blocks and no recurrence: per step, two hidden FC layers
    ///   (256, 128) over a centred window of 9 steps of the features. The window
    ///   is the paper network's local view, the receptive field of its two
    ///   kernel-5 conv blocks (1 + 4 + 4 = 9 steps, also the MA feature's
    ///   window), so the MLP sees per step what the CNN-BiLSTM's conv front end
    ///   sees and lacks only the sequence context; the widths give it about the
    ///   paper model's size (61,058 parameters at 12 inputs against 69,466).
    pub fn preset(name: &str) -> Option<Arch> {
        let paper = Arch::default();
        Some(match name {
            "cnn-bilstm" => paper,
            "cnn-bigru" => Arch {
                recurrent: Some(RecurrentKind::Gru),
                ..paper
            },
            "cnn-birnn" => Arch {
                recurrent: Some(RecurrentKind::Rnn),
                ..paper
            },
            "cnn-lstm" => Arch {
                bidirectional: false,
                ..paper
            },
            "bilstm" => Arch {
                conv: Vec::new(),
                ..paper
            },
            "cnn-bilstm-2layer" => Arch { layers: 2, ..paper },
            "mlp" => Arch {
                conv: Vec::new(),
                recurrent: None,
                window: 9,
                fc: vec![256, 128],
                ..paper
            },
            _ => return None,
        })
    }

    /// The table label of preset `name` ("CNN-BiLSTM (paper)", ..., "MLP").
    pub fn preset_label(name: &str) -> Option<&'static str> {
        Some(match name {
            "cnn-bilstm" => "CNN-BiLSTM (paper)",
            "cnn-bigru" => "CNN-BiGRU",
            "cnn-birnn" => "CNN-BiRNN",
            "cnn-lstm" => "CNN-LSTM (one-way)",
            "bilstm" => "BiLSTM (no conv blocks)",
            "cnn-bilstm-2layer" => "CNN-BiLSTM, 2 layers",
            "mlp" => "MLP (window 9)",
            _ => return None,
        })
    }

    /// The name of the preset this description is, if it is one.
    pub fn preset_name(&self) -> Option<&'static str> {
        PRESETS
            .into_iter()
            .find(|n| Arch::preset(n).as_ref() == Some(self))
    }

    /// The engine's description for `c_in` input channels and `out` outputs,
    /// with no data to take the kinematic head's parameters from: the paper
    /// robot and grid's ([`KinematicParams::default`]).
    pub fn describe(&self, c_in: usize, out: usize) -> ModelConfig {
        let kinematic = (self.head == HeadKind::Kinematic).then(KinematicParams::default);
        self.with_head(c_in, out, kinematic)
    }

    /// The engine's description for `c_in` input channels and `out` outputs,
    /// trained on `data`: a kinematic head takes the robot of the data's
    /// simulator profile and the fitted target scale (see [`HeadData`]).
    #[cfg(feature = "full")]
    pub fn for_data(
        &self,
        c_in: usize,
        out: usize,
        data: &HeadData<'_>,
    ) -> Result<ModelConfig, crate::robot::profile::ProfileError> {
        let kinematic = match self.head {
            HeadKind::Kinematic => Some(data.kinematic()?),
            HeadKind::Direct => None,
        };
        Ok(self.with_head(c_in, out, kinematic))
    }

    /// The description with the kinematic head's parameters `kinematic`
    /// (`None` for the direct head).
    fn with_head(
        &self,
        c_in: usize,
        out: usize,
        kinematic: Option<KinematicParams>,
    ) -> ModelConfig {
        ModelConfig {
            c_in,
            window: self.window,
            conv: self.conv.clone(),
            recurrent: self.recurrent.map(|kind| Recurrent {
                kind,
                bidirectional: self.bidirectional,
                layers: self.layers,
                hidden: self.hidden,
            }),
            fc: self.fc.clone(),
            out,
            head: self.head,
            kinematic,
        }
    }
}

/// What a kinematic head takes from its training data. Either part may be
/// missing: the target scale when no normaliser is fitted yet (a timing run),
/// the profile when the data carry none (imported logs); the head then keeps
/// the paper's ([`KinematicParams::default`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct HeadData<'a> {
    /// The target normaliser's mean and standard deviation (X, Y), mm.
    pub target_scale: Option<([f64; 2], [f64; 2])>,
    /// The data set's simulator profile (TOML text): the robot's link lengths,
    /// working and assembly modes.
    pub profile_toml: Option<&'a str>,
}

impl HeadData<'_> {
    /// The kinematic head's parameters.
    #[cfg(feature = "full")]
    fn kinematic(&self) -> Result<KinematicParams, crate::robot::profile::ProfileError> {
        let mut k = KinematicParams::default();
        if let Some((mean, std)) = self.target_scale {
            k.target_mean_mm = mean;
            k.target_std_mm = std;
        }
        if let Some(text) = self.profile_toml {
            let p = crate::robot::profile::Profile::from_toml_str(text, "the data set's profile")?;
            k.geometry = p.kinematic_geometry();
            k.working_mode = p.working_mode()?;
            k.assembly_mode = p.assembly_mode()?;
        }
        Ok(k)
    }
}

/// One FC width or a list of them.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(untagged)]
enum Widths {
    One(usize),
    Many(Vec<usize>),
}

/// The TOML (and JSON) form of [`Arch`]: every key optional, a preset to
/// start from, two ways to give the conv blocks.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArchToml {
    #[serde(skip_serializing_if = "Option::is_none")]
    preset: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    conv_layers: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    filters: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    kernel: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    recurrent: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bidirectional: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    layers: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    hidden: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    window: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    fc: Option<Widths>,
    #[serde(skip_serializing_if = "Option::is_none")]
    head: Option<HeadKind>,
    // Last: TOML writes arrays of tables after the plain keys.
    #[serde(skip_serializing_if = "Option::is_none")]
    conv: Option<Vec<ConvBlock>>,
}

impl TryFrom<ArchToml> for Arch {
    type Error = String;
    fn try_from(t: ArchToml) -> Result<Self, String> {
        let mut a = match &t.preset {
            Some(name) => Arch::preset(name).ok_or_else(|| {
                format!(
                    "preset `{name}` is not a model kind (one of {})",
                    PRESETS.join(", ")
                )
            })?,
            None => Arch::default(),
        };
        let uniform = t.conv_layers.is_some() || t.filters.is_some() || t.kernel.is_some();
        match t.conv {
            Some(_) if uniform => {
                return Err(
                    "give the conv blocks either as `conv = [...]` or as `conv_layers`, `filters` and `kernel`, not both"
                        .into(),
                )
            }
            Some(list) => a.conv = list,
            None if uniform => {
                let first = a.conv.first().copied().unwrap_or(PAPER_BLOCK);
                a.conv = ConvBlock::repeat(
                    t.conv_layers.unwrap_or(a.conv.len()),
                    t.filters.unwrap_or(first.filters),
                    t.kernel.unwrap_or(first.kernel),
                );
            }
            None => {}
        }
        if let Some(r) = t.recurrent {
            a.recurrent = match r.as_str() {
                "none" => None,
                other => Some(
                    RecurrentKind::ALL
                        .into_iter()
                        .find(|k| k.module() == other)
                        .ok_or_else(|| {
                            format!("recurrent `{other}` is not one of lstm, gru, rnn, none")
                        })?,
                ),
            };
        }
        a.bidirectional = t.bidirectional.unwrap_or(a.bidirectional);
        a.layers = t.layers.unwrap_or(a.layers);
        a.hidden = t.hidden.unwrap_or(a.hidden);
        a.window = t.window.unwrap_or(a.window);
        match t.fc {
            Some(Widths::One(w)) => a.fc = vec![w],
            Some(Widths::Many(ws)) => a.fc = ws,
            None => {}
        }
        a.head = t.head.unwrap_or(a.head);
        Ok(a)
    }
}

impl From<Arch> for ArchToml {
    fn from(a: Arch) -> Self {
        ArchToml {
            preset: None,
            conv_layers: None,
            filters: None,
            kernel: None,
            recurrent: Some(
                a.recurrent
                    .map_or("none", RecurrentKind::module)
                    .to_string(),
            ),
            bidirectional: Some(a.bidirectional),
            layers: Some(a.layers),
            hidden: Some(a.hidden),
            window: Some(a.window),
            fc: Some(Widths::Many(a.fc)),
            head: Some(a.head),
            conv: Some(a.conv),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_default_the_paper_network() {
        let paper = ModelConfig::default();
        assert_eq!(paper, Arch::default().describe(12, 2));
        assert_eq!(paper.num_params(), Some(69_466));
        assert_eq!(paper.conv, ConvBlock::repeat(2, 36, 5));
        assert_eq!(paper.recurrent, Some(Recurrent::bilstm(64)));
        assert_eq!((paper.head, paper.kinematic), (HeadKind::Direct, None));
    }

    #[cfg(feature = "full")]
    #[test]
    fn the_kinematic_head_takes_its_parameters_from_the_data() {
        let arch = Arch {
            head: HeadKind::Kinematic,
            ..Arch::default()
        };
        let paper = arch.describe(12, 2).kinematic.unwrap();
        assert_eq!(paper, KinematicParams::default());
        let data = HeadData {
            target_scale: Some(([1.0, -300.0], [90.0, 40.0])),
            profile_toml: Some(crate::robot::profile::PAPER_TOML),
        };
        let k = arch.for_data(12, 2, &data).unwrap().kinematic.unwrap();
        assert_eq!(
            (k.target_mean_mm, k.target_std_mm),
            ([1.0, -300.0], [90.0, 40.0])
        );
        assert_eq!(k.geometry, paper.geometry);
        let bad = HeadData {
            profile_toml: Some("name = 3"),
            ..HeadData::default()
        };
        assert!(arch.for_data(12, 2, &bad).is_err());
        // The direct head reads nothing of the data.
        assert_eq!(
            Arch::default().for_data(12, 2, &bad).unwrap(),
            ModelConfig::default()
        );
    }

    #[test]
    fn invalid_configs_are_named() {
        let paper = ModelConfig::default;
        let blocks = |kernel| {
            vec![
                ConvBlock {
                    filters: 3,
                    kernel: 3,
                },
                ConvBlock { filters: 3, kernel },
            ]
        };
        let kinematic = Arch {
            head: HeadKind::Kinematic,
            ..Arch::default()
        };
        let huge = Recurrent {
            layers: usize::MAX,
            ..Recurrent::bilstm(64)
        };
        for (cfg, want) in [
            (
                ModelConfig {
                    conv: blocks(4),
                    ..paper()
                },
                "kernel of conv block 2 must be odd (padding \"same\"), got 4",
            ),
            (
                ModelConfig {
                    conv: blocks(0),
                    ..paper()
                },
                "kernel of conv block 2 must be at least 1",
            ),
            (
                ModelConfig {
                    recurrent: Some(Recurrent::bilstm(0)),
                    ..paper()
                },
                "hidden must be at least 1",
            ),
            (
                ModelConfig {
                    window: 4,
                    ..paper()
                },
                "window must be odd (centred on its step), got 4",
            ),
            (
                ModelConfig {
                    fc: vec![8, 0],
                    ..paper()
                },
                "fc[1] must be at least 1",
            ),
            (
                ModelConfig {
                    recurrent: Some(huge),
                    ..paper()
                },
                "the model's sizes describe more parameters than memory can address",
            ),
            // The kinematic head needs its robot and maps to (X, Y); the direct one has none.
            (
                ModelConfig {
                    head: HeadKind::Kinematic,
                    ..paper()
                },
                "kinematic is missing: the kinematic head needs its robot description",
            ),
            (
                kinematic.describe(12, 3),
                "out must be 2 for the kinematic head, which maps to (X, Y) (got 3)",
            ),
            (
                ModelConfig {
                    kinematic: Some(KinematicParams::default()),
                    ..paper()
                },
                "kinematic is given (a robot description) but the head is direct",
            ),
        ] {
            assert_eq!(cfg.validate().unwrap_err().to_string(), want);
        }
        // Within a training config: the section and the file are named.
        let e = ModelConfig {
            fc: vec![0],
            ..paper()
        }
        .validate()
        .unwrap_err()
        .within("model")
        .at("m.toml");
        assert_eq!(e.to_string(), "m.toml: model.fc[0] must be at least 1");
    }

    #[test]
    fn descriptions_round_trip_and_old_files_read_as_the_cnn_bilstm() {
        let cfg = ModelConfig {
            window: 3,
            recurrent: Some(Recurrent {
                kind: RecurrentKind::Lstm,
                bidirectional: false,
                layers: 2,
                hidden: 5,
            }),
            fc: vec![7, 6],
            ..ModelConfig::default()
        };
        let text = serde_json::to_string(&cfg).unwrap();
        assert_eq!(serde_json::from_str::<ModelConfig>(&text).unwrap(), cfg);
        let none = ModelConfig {
            recurrent: None,
            ..ModelConfig::default()
        };
        let text = serde_json::to_string(&none).unwrap();
        assert!(text.contains("\"recurrent\":null"), "{text}");
        assert_eq!(serde_json::from_str::<ModelConfig>(&text).unwrap(), none);
        // What every model file before the description held.
        let old =
            r#"{"c_in":12,"conv_layers":2,"filters":36,"kernel":5,"hidden":64,"fc":64,"out":2}"#;
        assert_eq!(
            serde_json::from_str::<ModelConfig>(old).unwrap(),
            ModelConfig::default()
        );
        let typo =
            r#"{"c_in":12,"conv_layers":2,"filters":36,"kernel":5,"hiden":64,"fc":64,"out":2}"#;
        let e = serde_json::from_str::<ModelConfig>(typo).unwrap_err();
        assert!(e.to_string().contains("hiden"), "{e}");
    }
}
