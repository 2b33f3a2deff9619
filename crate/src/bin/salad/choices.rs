//! The command line's closed choices as `clap::ValueEnum`s: a wrong value is refused
//! by the parser with the list of valid ones.

use clap::ValueEnum;

/// The backend a command runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    Flex,
    Ndarray,
    /// burn's wgpu on the default adapter (built with `--features gpu`).
    #[cfg(feature = "gpu")]
    Wgpu,
}

impl Backend {
    pub fn device(self) -> burn::tensor::Device {
        match self {
            Backend::Flex => burn::tensor::Device::flex(),
            #[allow(deprecated)]
            Backend::Ndarray => burn::tensor::Device::ndarray(),
            #[cfg(feature = "gpu")]
            Backend::Wgpu => burn::tensor::Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
        }
    }
}

/// A model size (`DenoiserConfig::preset`; the VAE has web and paper).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    Web,
    Small,
    Paper,
}

impl Preset {
    pub fn as_str(self) -> &'static str {
        match self {
            Preset::Web => "web",
            Preset::Small => "small",
            Preset::Paper => "paper",
        }
    }
}

/// A VAE size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum VaePreset {
    Web,
    Paper,
}

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Split {
    Train,
    Val,
    Test,
    All,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
            Split::All => "all",
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The edits of `salad edit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EditKind {
    WordSwap,
    Refine,
    Reweight,
    Mirror,
    /// Keep frames and/or body parts of a source and regenerate the rest.
    Inpaint,
    /// The exact geometric left-right mirror of the source (no attention edit).
    Reflect,
}

/// Which limbs attention mirroring swaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MirrorPart {
    Lower,
    Upper,
    All,
}

impl MirrorPart {
    pub fn as_str(self) -> &'static str {
        match self {
            MirrorPart::Lower => "lower",
            MirrorPart::Upper => "upper",
            MirrorPart::All => "all",
        }
    }
}

/// The camera of a PNG strip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ViewArg {
    Side,
    Front,
    ThreeQuarter,
}
