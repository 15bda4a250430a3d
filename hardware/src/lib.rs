//! # pulvinus-hardware
//!
//! The evolved robot on its real servo bus: AX-18A servos on one
//! half-duplex serial line (a USB2AX), Dynamixel protocol 1.0.
//!
//! - [`protocol`]: packets, checksums, error bits, the control table and
//!   angle ↔ position conversions (the servo side, which rustypot lacks).
//! - [`bus`]: the bus as the robot's driver uses it, over rustypot, with
//!   retries, named errors and the safety rules (±90°, a speed cap,
//!   torque off on the way out).
//! - [`virtual_bus`]: N simulated AX-18A servos behind a pseudo-terminal,
//!   for tests and demos without servos.
//! - [`replay`]: runs an evolved controller on the bus in real time and
//!   records the measured trace, scored like a simulated one.
//! - [`worker`]: the hardware worker that takes hardware tasks from the
//!   master.

pub mod bus;
pub mod protocol;
pub mod replay;
pub mod virtual_bus;
pub mod worker;

pub use bus::{Bus, BusError, BusOptions};
pub use virtual_bus::{Faults, RunningBus, VirtualBus};
