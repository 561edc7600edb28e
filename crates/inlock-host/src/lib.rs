//! InLock host library: reading and verifying device frames from serial ports or any
//! `std::io::Read`, recording them to MCAP, reading recordings back, re-estimating and
//! exporting. The `inlock` command (src/main.rs) is a thin layer over these modules.

pub mod attitude;
pub mod clock;
pub mod export;
pub mod health;
pub mod quaternion;
pub mod reader;
pub mod record;
pub mod recording;
pub mod replay;
pub mod ros2;
pub mod scan;
pub mod selftest;
pub mod serial;
pub mod setconfig;

pub use reader::{Event, FrameReader, LinkStats};
pub use recording::{GroundTruth, Recording, RecordingError, RecordingMeta, RecordingWriter};
