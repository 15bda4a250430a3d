//! The servo bus as the hardware worker drives it: a serial port and
//! Dynamixel protocol 1.0 through `rustypot` (Pollen Robotics), with what
//! a long unattended session needs on top: a bounded retry, errors that
//! name the servo and say what went wrong, and safety.
//!
//! Safety lives here, so no caller can skip it: goals are clamped to ±90°
//! and every moving speed to the configured cap before they are sent, and
//! the bus remembers which servos it turned torque on for and turns it off
//! again when it is dropped (on exit, on error, during a panic's unwind).

use crate::protocol::{
    self, AX18A_MODEL, SAFE_POSITIONS, address, angle_from_position, describe_errors,
    position_from_angle, speed_units,
};
use rustypot::{CommunicationErrorKind, DynamixelProtocolHandler};
use serialport::SerialPort;
use std::collections::BTreeSet;
use std::io;
use std::time::Duration;

/// How the bus is opened and retried.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusOptions {
    pub baud: u32,
    /// How long to wait for each status packet.
    pub timeout: Duration,
    /// Attempts per request (a lost or corrupt reply is retried).
    pub attempts: u32,
    /// The fastest any servo is ever told to move, rad/s.
    pub max_speed: f64,
}

impl Default for BusOptions {
    /// 1 Mbps (the AX-18A's factory rate), 20 ms, 3 attempts, 300 °/s (the
    /// simulated servo's top speed).
    fn default() -> Self {
        BusOptions {
            baud: 1_000_000,
            timeout: Duration::from_millis(20),
            attempts: 3,
            max_speed: 300f64.to_radians(),
        }
    }
}

/// What went wrong on the bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("cannot open serial port {path}: {source}")]
    Open {
        path: String,
        source: serialport::Error,
    },
    #[error(
        "servo {id} did not answer {what} ({attempts} attempts, {timeout_ms} ms each): is it connected, powered, and set to this baud rate?"
    )]
    NoReply {
        id: u8,
        what: &'static str,
        attempts: u32,
        timeout_ms: u128,
    },
    #[error("servo {id} answered {what} with a corrupt packet ({detail}), {attempts} times")]
    Corrupt {
        id: u8,
        what: &'static str,
        detail: String,
        attempts: u32,
    },
    #[error("servo {id} reports {errors} (error byte 0x{byte:02X}) in its answer to {what}")]
    ServoError {
        id: u8,
        what: &'static str,
        byte: u8,
        errors: String,
    },
    #[error("the serial port {path} is gone ({detail}): was the adapter unplugged?")]
    PortGone { path: String, detail: String },
    #[error("refusing to move: {0}")]
    Refused(String),
}

/// One servo that answered a scan.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FoundServo {
    pub id: u8,
    pub model: u16,
    pub position: u16,
}

impl FoundServo {
    pub fn angle(&self) -> f64 {
        angle_from_position(self.position)
    }
}

/// How one failed attempt is to be treated.
enum Failure {
    NoReply,
    Corrupt(String),
    PortGone(String),
}

fn classify(error: Box<dyn std::error::Error>) -> Failure {
    if let Some(e) = error.downcast_ref::<io::Error>() {
        return match e.kind() {
            io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock => Failure::NoReply,
            _ => Failure::PortGone(e.to_string()),
        };
    }
    if let Some(e) = error.downcast_ref::<CommunicationErrorKind>() {
        return match e {
            // rustypot reports a failed write, or input that will not drain,
            // as a timeout; a missing reply comes as an io timeout instead.
            CommunicationErrorKind::TimeoutError => {
                Failure::PortGone("writing to the port failed".into())
            }
            other => Failure::Corrupt(other.to_string()),
        };
    }
    if let Some(e) = error.downcast_ref::<serialport::Error>() {
        return Failure::PortGone(e.to_string());
    }
    Failure::Corrupt(error.to_string())
}

/// An open bus.
pub struct Bus {
    port: Box<dyn SerialPort>,
    io: DynamixelProtocolHandler,
    path: String,
    options: BusOptions,
    torque_on: BTreeSet<u8>,
}

impl Bus {
    pub fn open(path: &str, options: BusOptions) -> Result<Self, BusError> {
        let port = serialport::new(path, options.baud)
            .timeout(options.timeout)
            .open()
            .map_err(|source| BusError::Open {
                path: path.into(),
                source,
            })?;
        Ok(Bus {
            port,
            io: DynamixelProtocolHandler::v1(),
            path: path.into(),
            options,
            torque_on: BTreeSet::new(),
        })
    }

    pub fn path(&self) -> &str {
        &self.path
    }

    pub fn options(&self) -> &BusOptions {
        &self.options
    }

    fn gone(&self, detail: String) -> BusError {
        BusError::PortGone {
            path: self.path.clone(),
            detail,
        }
    }

    /// Runs a request with the bounded retry; a servo's error bits fail it.
    fn request<T>(
        &mut self,
        id: u8,
        what: &'static str,
        mut attempt: impl FnMut(
            &DynamixelProtocolHandler,
            &mut dyn SerialPort,
        ) -> Result<(T, u8), Box<dyn std::error::Error>>,
    ) -> Result<T, BusError> {
        let attempts = self.options.attempts.max(1);
        let mut last = Failure::NoReply;
        for _ in 0..attempts {
            match attempt(&self.io, self.port.as_mut()) {
                Ok((value, 0)) => return Ok(value),
                Ok((_, byte)) => {
                    return Err(BusError::ServoError {
                        id,
                        what,
                        byte,
                        errors: describe_errors(byte),
                    });
                }
                Err(e) => match classify(e) {
                    Failure::PortGone(detail) => return Err(self.gone(detail)),
                    other => last = other,
                },
            }
        }
        Err(match last {
            Failure::NoReply => BusError::NoReply {
                id,
                what,
                attempts,
                timeout_ms: self.options.timeout.as_millis(),
            },
            Failure::Corrupt(detail) => BusError::Corrupt {
                id,
                what,
                detail,
                attempts,
            },
            Failure::PortGone(detail) => self.gone(detail),
        })
    }

    /// Reads `length` bytes at `addr` of servo `id`.
    pub fn read(
        &mut self,
        id: u8,
        addr: u8,
        length: u8,
        what: &'static str,
    ) -> Result<Vec<u8>, BusError> {
        let bytes = self.request(id, what, |io, port| {
            io.read_with_error(port, id, addr, length)
                .map(|(v, e)| (v, e.byte()))
        })?;
        if bytes.len() != length as usize {
            return Err(BusError::Corrupt {
                id,
                what,
                detail: format!("{} bytes instead of {length}", bytes.len()),
                attempts: 1,
            });
        }
        Ok(bytes)
    }

    fn read_u16(&mut self, id: u8, addr: u8, what: &'static str) -> Result<u16, BusError> {
        let b = self.read(id, addr, 2, what)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    /// Writes `data` at `addr` of servo `id` and waits for its status.
    pub fn write(
        &mut self,
        id: u8,
        addr: u8,
        data: &[u8],
        what: &'static str,
    ) -> Result<(), BusError> {
        self.request(id, what, |io, port| {
            io.write_with_error(port, id, addr, data)
                .map(|e| ((), e.byte()))
        })
    }

    /// Whether a servo with this ID answers, and its model number and
    /// position. A servo that is absent costs one timeout per attempt.
    pub fn probe(&mut self, id: u8) -> Result<Option<FoundServo>, BusError> {
        match self.read_u16(id, address::MODEL_NUMBER, "READ model number") {
            Ok(model) => {
                let position = self.present_position(id)?;
                Ok(Some(FoundServo {
                    id,
                    model,
                    position,
                }))
            }
            Err(BusError::NoReply { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Every servo that answers among `ids`.
    pub fn scan(&mut self, ids: impl IntoIterator<Item = u8>) -> Result<Vec<FoundServo>, BusError> {
        let mut found = Vec::new();
        for id in ids {
            if let Some(servo) = self.probe(id)? {
                found.push(servo);
            }
        }
        Ok(found)
    }

    pub fn present_position(&mut self, id: u8) -> Result<u16, BusError> {
        self.read_u16(id, address::PRESENT_POSITION, "READ present position")
    }

    /// Checks that every one of `ids` answers and is an AX-18A.
    pub fn check_servos(&mut self, ids: &[u8]) -> Result<(), BusError> {
        let mut missing = Vec::new();
        for &id in ids {
            match self.probe(id)? {
                None => missing.push(id),
                Some(s) if s.model != AX18A_MODEL => {
                    return Err(BusError::Refused(format!(
                        "servo {id} is model {}, not an AX-18A ({AX18A_MODEL})",
                        s.model
                    )));
                }
                Some(_) => {}
            }
        }
        if missing.is_empty() {
            Ok(())
        } else {
            Err(BusError::Refused(format!(
                "the body plan needs servos {ids:?} on the bus; {missing:?} did not answer"
            )))
        }
    }

    /// SYNC_WRITE one byte to the same address of several servos.
    fn sync_write(&mut self, ids: &[u8], addr: u8, data: &[Vec<u8>]) -> Result<(), BusError> {
        if ids.is_empty() {
            return Ok(());
        }
        self.io
            .sync_write(self.port.as_mut(), ids, addr, data)
            .map_err(|e| match classify(e) {
                Failure::PortGone(d) | Failure::Corrupt(d) => self.gone(d),
                Failure::NoReply => self.gone("write timed out".into()),
            })
    }

    /// Torque on or off for these servos, in one SYNC_WRITE.
    pub fn set_torque(&mut self, ids: &[u8], on: bool) -> Result<(), BusError> {
        let data = vec![vec![on as u8]; ids.len()];
        if on {
            // Remember first: if the write half-succeeds, drop still cleans up.
            self.torque_on.extend(ids);
        }
        self.sync_write(ids, address::TORQUE_ENABLE, &data)?;
        if !on {
            for id in ids {
                self.torque_on.remove(id);
            }
        }
        Ok(())
    }

    /// Turns torque off for these servos and reads it back from each: a
    /// SYNC_WRITE has no reply, so only the read-back shows it arrived.
    pub fn torque_off(&mut self, ids: &[u8]) -> Result<(), BusError> {
        self.set_torque(ids, false)?;
        for &id in ids {
            let on = self.read(id, address::TORQUE_ENABLE, 1, "READ torque enable")?;
            if on[0] != 0 {
                self.torque_on.insert(id);
                return Err(BusError::Refused(format!(
                    "servo {id} still has torque on after being told to turn it off"
                )));
            }
        }
        Ok(())
    }

    /// Turns torque off on every servo this bus turned it on for.
    pub fn release(&mut self) -> Result<(), BusError> {
        let ids: Vec<u8> = self.torque_on.iter().copied().collect();
        self.torque_off(&ids)
    }

    /// One SYNC_WRITE of goal position and moving speed for every servo:
    /// goals as joint angles (clamped to ±90°), speed capped.
    pub fn move_to(&mut self, ids: &[u8], angles: &[f64], speed: f64) -> Result<(), BusError> {
        if ids.len() != angles.len() {
            return Err(BusError::Refused(format!(
                "{} goals for {} servos",
                angles.len(),
                ids.len()
            )));
        }
        let speed = speed_units(speed.min(self.options.max_speed));
        let data: Vec<Vec<u8>> = angles
            .iter()
            .map(|&a| {
                let goal = position_from_angle(a);
                // position_from_angle clamps; this guards the guard.
                assert!((SAFE_POSITIONS.0..=SAFE_POSITIONS.1).contains(&goal));
                let mut d = goal.to_le_bytes().to_vec();
                d.extend(speed.to_le_bytes());
                d
            })
            .collect();
        self.sync_write(ids, address::GOAL_POSITION, &data)
    }

    /// The present positions of these servos as joint angles.
    pub fn angles(&mut self, ids: &[u8]) -> Result<Vec<f64>, BusError> {
        ids.iter()
            .map(|&id| self.present_position(id).map(protocol::angle_from_position))
            .collect()
    }
}

impl Drop for Bus {
    fn drop(&mut self) {
        if !self.torque_on.is_empty() {
            if let Err(e) = self.release() {
                tracing::error!("could not turn torque off on {}: {e}", self.path);
            } else {
                tracing::info!("torque off on {}", self.path);
            }
        }
    }
}
