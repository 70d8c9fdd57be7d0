//! rp-dataset: the native on-disk dataset format of rightplace (`dataset.json` + `.npy` arrays +
//! PNG images + `candidates.txt`), with a deterministic writer (a `DatasetSink`) and a validating
//! reader. See README.md for the layout.

pub mod error;
pub mod manifest;
pub mod npy;
pub mod reader;
pub mod writer;

pub use error::{DatasetError, Result};
pub use manifest::{FORMAT_NAME, FORMAT_VERSION, Manifest};
pub use reader::{NativeDataset, ValidationReport};
pub use writer::{NativeWriter, write_dataset};

/// Generates a synth preset config straight into `dir` in the native format.
pub fn generate_to_dir(
    cfg: &rp_synth::SynthConfig,
    dir: &std::path::Path,
) -> std::result::Result<rp_synth::Summary, GenerateError> {
    let mut w = NativeWriter::create(dir)?.with_storage(cfg.scans.storage, cfg.cutouts.xyz_storage);
    Ok(rp_synth::generate(cfg, &mut w)?)
}

/// Generation into a directory failed.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Synth(#[from] rp_synth::SynthError),
}
