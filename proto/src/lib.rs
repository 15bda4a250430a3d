//! # pulvinus-proto
//!
//! The gRPC service of the wire contract in `proto/pulvinus/v1/` (the
//! `.proto` files beside this crate): the master's `Work` stream. The
//! message types are pulvinus-common's (`pulvinus_common::proto::v1`);
//! this crate adds only the tonic client and server.

/// Generated tonic client and server for `pulvinus.v1.Master`.
#[allow(clippy::all, missing_docs)]
pub mod v1 {
    include!(concat!(env!("OUT_DIR"), "/pulvinus.v1.rs"));
}

pub use pulvinus_common::proto::v1 as messages;

/// The protocol version this build speaks.
pub const PROTOCOL_VERSION: u32 = 4;

/// Largest message either side accepts, bytes. Genomes are a few KB and a
/// full trace of a 5 s episode under 100 KB.
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;
