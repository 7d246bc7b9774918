//! Files a run writes, all into one [`OutputFolder`]. Every file is written
//! under a temporary name and renamed when complete ([`AtomicFile`]), so a
//! crash never leaves a half-written file; the CSV time series is extended by
//! rewrite-and-rename too (see [`timeseries`]).

pub mod atomic;
pub mod checkpoint;
pub mod folder;
pub mod frames;
pub mod progress;
pub mod pvd;
pub mod summary;
pub mod timeseries;
pub mod vtu;

pub use atomic::{write_atomic, AtomicFile};
pub use checkpoint::Checkpoint;
pub use folder::OutputFolder;
pub use frames::{write_piece, Frames};
pub use progress::{Progress, ProgressMode};
pub use pvd::Pvd;
pub use summary::{read_summary, Summary};
pub use timeseries::{columns_with, TimeSeries, Value, SOLVER_COLUMNS};
pub use vtu::{read_frame, read_vtu, write_pvtu, write_vtu, VtuData};
