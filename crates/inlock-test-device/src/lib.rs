//! Test support for the host tools (`inlock`, `inlock-bridge`): the device played by a test.
//! [`frames`] makes plausible device frames, [`pty`] carries them to the program under test over
//! a real pseudo-terminal, which it opens like a serial port.
//!
//! A dev-dependency only: nothing here is built into the tools.

pub mod frames;
pub mod pty;
