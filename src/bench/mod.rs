//! The library side of `hydraview bench`: looping a recording until it
//! holds enough scans ([`looped`]), reading the process's CPU and memory
//! from `/proc` ([`process`]), turning a run's published frames and its
//! subscribers' lines into [`Figures`] ([`measure`]), and printing them as
//! a table against the targets ([`figures`]). The CLI keeps only what is
//! its own: arguments, the subscriber processes, the pipeline thread and
//! the report file.

pub mod figures;
pub mod looped;
pub mod measure;
pub mod process;

pub use figures::{Figures, Gaps};
pub use looped::{write_looped, LoopError, Looped};
pub use measure::{MeasureError, Measurement, ProcessSample, RunOutput};
pub use process::{CpuSample, ProcError, ThreadTimes};
