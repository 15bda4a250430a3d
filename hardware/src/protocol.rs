//! Dynamixel protocol 1.0 as the AX-18A speaks it (docs/model.md §9): framing
//! and checksums, the instruction set, status error bits, the control
//! table, and conversions between joint angles and positions.
//!
//! The client side of the bus talks through `rustypot` (see [`crate::bus`]).
//! This module is what rustypot does not offer: the servo side, a decoder
//! that pulls instruction packets off a byte stream and an encoder for
//! status packets, which the virtual bus needs; the same encoder builds
//! instruction packets for the byte-level tests against the protocol
//! documentation.

use std::f64::consts::FRAC_PI_2;

/// Every packet starts with these two bytes.
pub const HEADER: [u8; 2] = [0xFF, 0xFF];
/// Addresses every servo; servos never answer it.
pub const BROADCAST_ID: u8 = 0xFE;
/// The highest ID a servo can have.
pub const MAX_ID: u8 = 0xFD;
/// Model number of the AX-18A (control table address 0).
pub const AX18A_MODEL: u16 = 18;

/// Instruction codes.
pub mod instruction {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REG_WRITE: u8 = 0x04;
    pub const ACTION: u8 = 0x05;
    pub const RESET: u8 = 0x06;
    pub const SYNC_WRITE: u8 = 0x83;
}

/// Bits of a status packet's error byte.
pub mod error_bit {
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    pub const ANGLE_LIMIT: u8 = 1 << 1;
    pub const OVERHEATING: u8 = 1 << 2;
    pub const RANGE: u8 = 1 << 3;
    pub const CHECKSUM: u8 = 1 << 4;
    pub const OVERLOAD: u8 = 1 << 5;
    pub const INSTRUCTION: u8 = 1 << 6;
}

/// The error byte in words, e.g. "overload, overheating".
pub fn describe_errors(byte: u8) -> String {
    const NAMES: [(u8, &str); 7] = [
        (error_bit::INSTRUCTION, "instruction error"),
        (error_bit::OVERLOAD, "overload"),
        (error_bit::CHECKSUM, "checksum error"),
        (error_bit::RANGE, "range error"),
        (error_bit::OVERHEATING, "overheating"),
        (error_bit::ANGLE_LIMIT, "angle limit error"),
        (error_bit::INPUT_VOLTAGE, "input voltage error"),
    ];
    let names: Vec<&str> = NAMES
        .iter()
        .filter(|(bit, _)| byte & bit != 0)
        .map(|(_, name)| *name)
        .collect();
    if names.is_empty() {
        "no error".into()
    } else {
        names.join(", ")
    }
}

/// Control table addresses of the AX-18A (little-endian pairs).
pub mod address {
    pub const MODEL_NUMBER: u8 = 0;
    pub const FIRMWARE_VERSION: u8 = 2;
    pub const ID: u8 = 3;
    pub const BAUD_RATE: u8 = 4;
    pub const RETURN_DELAY_TIME: u8 = 5;
    pub const CW_ANGLE_LIMIT: u8 = 6;
    pub const CCW_ANGLE_LIMIT: u8 = 8;
    pub const TEMPERATURE_LIMIT: u8 = 11;
    pub const MIN_VOLTAGE: u8 = 12;
    pub const MAX_VOLTAGE: u8 = 13;
    pub const MAX_TORQUE: u8 = 14;
    pub const STATUS_RETURN_LEVEL: u8 = 16;
    pub const ALARM_LED: u8 = 17;
    pub const SHUTDOWN: u8 = 18;
    pub const TORQUE_ENABLE: u8 = 24;
    pub const LED: u8 = 25;
    pub const CW_COMPLIANCE_MARGIN: u8 = 26;
    pub const CCW_COMPLIANCE_MARGIN: u8 = 27;
    pub const CW_COMPLIANCE_SLOPE: u8 = 28;
    pub const CCW_COMPLIANCE_SLOPE: u8 = 29;
    pub const GOAL_POSITION: u8 = 30;
    pub const MOVING_SPEED: u8 = 32;
    pub const TORQUE_LIMIT: u8 = 34;
    pub const PRESENT_POSITION: u8 = 36;
    pub const PRESENT_SPEED: u8 = 38;
    pub const PRESENT_LOAD: u8 = 40;
    pub const PRESENT_VOLTAGE: u8 = 42;
    pub const PRESENT_TEMPERATURE: u8 = 43;
    pub const REGISTERED: u8 = 44;
    pub const MOVING: u8 = 46;
    pub const LOCK: u8 = 47;
    pub const PUNCH: u8 = 48;
    /// One past the last address.
    pub const TABLE_LENGTH: usize = 50;
}

/// The checksum of a packet body (ID through the last parameter):
/// `~(sum) & 0xFF`.
pub fn checksum(body: &[u8]) -> u8 {
    !body.iter().fold(0u8, |sum, b| sum.wrapping_add(*b))
}

/// A packet that cannot be put on the wire.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("a packet carries at most 253 parameter bytes; this one has {0}")]
    TooLong(usize),
    #[error("sync write entry for servo {id} has {found} data bytes; every entry needs {expected}")]
    RaggedSyncWrite {
        id: u8,
        expected: usize,
        found: usize,
    },
    #[error("a sync write needs at least one servo")]
    EmptySyncWrite,
}

/// One packet: an instruction (to a servo) or a status (from one). For a
/// status packet `code` is the error byte.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub id: u8,
    pub code: u8,
    pub params: Vec<u8>,
}

impl Packet {
    pub fn new(id: u8, code: u8, params: Vec<u8>) -> Self {
        Packet { id, code, params }
    }

    /// The bytes on the wire: `FF FF ID LEN CODE PARAMS… CHK`, LEN = params + 2.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        if self.params.len() > 253 {
            return Err(EncodeError::TooLong(self.params.len()));
        }
        let mut bytes = Vec::with_capacity(self.params.len() + 6);
        bytes.extend_from_slice(&HEADER);
        bytes.push(self.id);
        bytes.push(self.params.len() as u8 + 2);
        bytes.push(self.code);
        bytes.extend_from_slice(&self.params);
        bytes.push(checksum(&bytes[2..]));
        Ok(bytes)
    }

    pub fn ping(id: u8) -> Self {
        Packet::new(id, instruction::PING, vec![])
    }

    pub fn read(id: u8, address: u8, length: u8) -> Self {
        Packet::new(id, instruction::READ, vec![address, length])
    }

    pub fn write(id: u8, address: u8, data: &[u8]) -> Self {
        let mut params = vec![address];
        params.extend_from_slice(data);
        Packet::new(id, instruction::WRITE, params)
    }

    /// SYNC_WRITE: the same `address` written on several servos, one entry
    /// (ID, data) each, every data the same length.
    pub fn sync_write(address: u8, entries: &[(u8, Vec<u8>)]) -> Result<Self, EncodeError> {
        let length = entries.first().ok_or(EncodeError::EmptySyncWrite)?.1.len();
        let mut params = vec![address, length as u8];
        for (id, data) in entries {
            if data.len() != length {
                return Err(EncodeError::RaggedSyncWrite {
                    id: *id,
                    expected: length,
                    found: data.len(),
                });
            }
            params.push(*id);
            params.extend_from_slice(data);
        }
        Ok(Packet::new(BROADCAST_ID, instruction::SYNC_WRITE, params))
    }
}

/// Something wrong with bytes that looked like a packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("packet for servo {id} has checksum 0x{found:02X}, expected 0x{expected:02X}; dropped")]
    Checksum { id: u8, expected: u8, found: u8 },
}

/// Pulls packets out of a byte stream that may start mid-packet or carry
/// noise: bytes before a header are skipped, a packet with a bad checksum
/// is reported and dropped, and a packet split across reads is waited for.
#[derive(Debug, Default)]
pub struct Decoder {
    buffer: Vec<u8>,
}

impl Decoder {
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// The next whole packet, if one has arrived.
    pub fn next_packet(&mut self) -> Option<Result<Packet, FrameError>> {
        loop {
            let start = self.buffer.windows(2).position(|w| w == HEADER)?;
            self.buffer.drain(..start);
            if self.buffer.len() < 4 {
                return None;
            }
            // No servo has ID 0xFF; a third 0xFF means the header starts one
            // byte later. A length below 2 cannot frame a packet.
            if self.buffer[2] == 0xFF || self.buffer[3] < 2 {
                self.buffer.drain(..1);
                continue;
            }
            let total = 4 + self.buffer[3] as usize;
            if self.buffer.len() < total {
                return None;
            }
            let frame: Vec<u8> = self.buffer.drain(..total).collect();
            let id = frame[2];
            let expected = checksum(&frame[2..total - 1]);
            let found = frame[total - 1];
            if expected != found {
                return Some(Err(FrameError::Checksum {
                    id,
                    expected,
                    found,
                }));
            }
            return Some(Ok(Packet::new(id, frame[4], frame[5..total - 1].to_vec())));
        }
    }

    /// Bytes held back waiting for the rest of a packet.
    pub fn pending(&self) -> usize {
        self.buffer.len()
    }
}

/// The centre position (0 rad).
pub const CENTRE: u16 = 512;
/// Position units per degree: 1024 units span 300°.
pub const UNITS_PER_DEGREE: f64 = 1024.0 / 300.0;
/// The furthest a servo is ever commanded from the centre: ±90°
/// (512 ± 307), the model's joint range.
pub const SAFE_ANGLE: f64 = FRAC_PI_2;
/// Lowest and highest position ever commanded.
pub const SAFE_POSITIONS: (u16, u16) = (CENTRE - 307, CENTRE + 307);
/// rpm per unit of Moving Speed and Present Speed.
pub const RPM_PER_SPEED_UNIT: f64 = 0.111;
/// The AX-18A's no-load speed at 12 V, rpm: Moving Speed 0 means "as fast
/// as it goes", and no setting goes faster.
pub const NO_LOAD_RPM: f64 = 97.0;

/// The goal position for a joint angle (rad), clamped to ±90°.
pub fn position_from_angle(angle: f64) -> u16 {
    let angle = if angle.is_finite() {
        angle.clamp(-SAFE_ANGLE, SAFE_ANGLE)
    } else {
        0.0
    };
    let position = (CENTRE as f64 + angle.to_degrees() * UNITS_PER_DEGREE).round() as u16;
    position.clamp(SAFE_POSITIONS.0, SAFE_POSITIONS.1)
}

/// The joint angle (rad) of a position.
pub fn angle_from_position(position: u16) -> f64 {
    ((position as f64 - CENTRE as f64) / UNITS_PER_DEGREE).to_radians()
}

/// Moving Speed units for an angular speed (rad/s): at least 1, because 0
/// would mean "no limit".
pub fn speed_units(radians_per_second: f64) -> u16 {
    let rpm = radians_per_second.abs() * 60.0 / std::f64::consts::TAU;
    ((rpm / RPM_PER_SPEED_UNIT).round() as u16).clamp(1, 1023)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Byte sequences worked out by hand from the protocol 1.0 rules
    // (FF FF ID LEN INST PARAMS CHK, LEN = params + 2,
    // CHK = ~(ID + LEN + INST + params)), and checked against the examples
    // of the ROBOTIS e-Manual where it gives one.

    #[test]
    fn ping_packet() {
        // ~(0x01 + 0x02 + 0x01) = ~0x04 = 0xFB (e-Manual's ping example).
        assert_eq!(
            Packet::ping(1).encode().unwrap(),
            [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]
        );
        // Its answer: FF FF 01 02 00 FC.
        assert_eq!(
            Packet::new(1, 0, vec![]).encode().unwrap(),
            [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC]
        );
    }

    #[test]
    fn read_packet() {
        // Read the internal temperature (0x2B, 1 byte) of ID 1:
        // ~(01 + 04 + 02 + 2B + 01) = ~0x33 = 0xCC.
        assert_eq!(
            Packet::read(1, 0x2B, 1).encode().unwrap(),
            [0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC]
        );
        // Its answer, 32 °C: ~(01 + 03 + 00 + 20) = ~0x24 = 0xDB.
        assert_eq!(
            Packet::new(1, 0, vec![0x20]).encode().unwrap(),
            [0xFF, 0xFF, 0x01, 0x03, 0x00, 0x20, 0xDB]
        );
        // Present position of ID 3: ~(03 + 04 + 02 + 24 + 02) = ~0x2F = 0xD0.
        assert_eq!(
            Packet::read(3, address::PRESENT_POSITION, 2)
                .encode()
                .unwrap(),
            [0xFF, 0xFF, 0x03, 0x04, 0x02, 0x24, 0x02, 0xD0]
        );
    }

    #[test]
    fn write_packet() {
        // Set every servo's ID to 1 (e-Manual): FF FF FE 04 03 03 01 F6.
        assert_eq!(
            Packet::write(BROADCAST_ID, address::ID, &[1])
                .encode()
                .unwrap(),
            [0xFF, 0xFF, 0xFE, 0x04, 0x03, 0x03, 0x01, 0xF6]
        );
        // Torque on for ID 2: ~(02 + 04 + 03 + 18 + 01) = ~0x22 = 0xDD.
        assert_eq!(
            Packet::write(2, address::TORQUE_ENABLE, &[1])
                .encode()
                .unwrap(),
            [0xFF, 0xFF, 0x02, 0x04, 0x03, 0x18, 0x01, 0xDD]
        );
        // Goal position 512 (0x0200) for ID 1:
        // ~(01 + 05 + 03 + 1E + 00 + 02) = ~0x29 = 0xD6.
        assert_eq!(
            Packet::write(1, address::GOAL_POSITION, &[0x00, 0x02])
                .encode()
                .unwrap(),
            [0xFF, 0xFF, 0x01, 0x05, 0x03, 0x1E, 0x00, 0x02, 0xD6]
        );
    }

    #[test]
    fn sync_write_packet() {
        // The e-Manual's example: goal position and moving speed for IDs
        // 0-3 (0x010 / 0x150, 0x220 / 0x360, 0x030 / 0x170, 0x220 / 0x380).
        let entries = vec![
            (0, vec![0x10, 0x00, 0x50, 0x01]),
            (1, vec![0x20, 0x02, 0x60, 0x03]),
            (2, vec![0x30, 0x00, 0x70, 0x01]),
            (3, vec![0x20, 0x02, 0x80, 0x03]),
        ];
        let bytes = Packet::sync_write(address::GOAL_POSITION, &entries)
            .unwrap()
            .encode()
            .unwrap();
        assert_eq!(
            bytes,
            [
                0xFF, 0xFF, 0xFE, 0x18, 0x83, 0x1E, 0x04, 0x00, 0x10, 0x00, 0x50, 0x01, 0x01, 0x20,
                0x02, 0x60, 0x03, 0x02, 0x30, 0x00, 0x70, 0x01, 0x03, 0x20, 0x02, 0x80, 0x03, 0x12
            ]
        );
        // Two servos, one byte each (torque off): LEN = 2 + 2 + 2·2 = 8,
        // ~(FE + 08 + 83 + 18 + 01 + 01 + 00 + 02 + 00) mod 256.
        let bytes = Packet::sync_write(address::TORQUE_ENABLE, &[(1, vec![0]), (2, vec![0])])
            .unwrap()
            .encode()
            .unwrap();
        let sum: u32 = [0xFE, 0x08, 0x83, 0x18, 0x01, 0x01, 0x00, 0x02, 0x00]
            .iter()
            .sum();
        assert_eq!(
            bytes,
            [
                0xFF,
                0xFF,
                0xFE,
                0x08,
                0x83,
                0x18,
                0x01,
                0x01,
                0x00,
                0x02,
                0x00,
                !(sum as u8)
            ]
        );
        assert_eq!(
            Packet::sync_write(30, &[(1, vec![0, 2]), (2, vec![0])]),
            Err(EncodeError::RaggedSyncWrite {
                id: 2,
                expected: 2,
                found: 1
            })
        );
        assert_eq!(
            Packet::sync_write(30, &[]),
            Err(EncodeError::EmptySyncWrite)
        );
    }

    #[test]
    fn checksum_rule() {
        assert_eq!(checksum(&[]), 0xFF);
        assert_eq!(checksum(&[0xFF]), 0x00);
        // Wraps modulo 256: 0xFE + 0x04 = 0x102 → 0x02 → ~ = 0xFD.
        assert_eq!(checksum(&[0xFE, 0x04]), 0xFD);
        for id in 0..=MAX_ID {
            let bytes = Packet::read(id, 36, 2).encode().unwrap();
            let sum = bytes[2..].iter().fold(0u8, |s, b| s.wrapping_add(*b));
            assert_eq!(sum, 0xFF, "body plus checksum sums to 0xFF");
        }
    }

    #[test]
    fn decoder_resyncs_and_rejects_bad_checksums() {
        let mut d = Decoder::default();
        let good = Packet::read(1, 36, 2).encode().unwrap();
        let mut bad = Packet::ping(2).encode().unwrap();
        *bad.last_mut().unwrap() ^= 0x55;
        let mut stream = vec![0x00, 0x13, 0xFF];
        stream.extend(&bad);
        stream.extend(&good[..5]);
        d.push(&stream);
        assert!(matches!(
            d.next_packet(),
            Some(Err(FrameError::Checksum { id: 2, .. }))
        ));
        assert_eq!(d.next_packet(), None, "waits for the rest");
        d.push(&good[5..]);
        assert_eq!(d.next_packet(), Some(Ok(Packet::read(1, 36, 2))));
        assert_eq!(d.next_packet(), None);
        assert_eq!(d.pending(), 0);
        // A header of three 0xFF starts one byte later.
        d.push(&[0xFF]);
        d.push(&Packet::ping(7).encode().unwrap());
        assert_eq!(d.next_packet(), Some(Ok(Packet::ping(7))));
    }

    #[test]
    fn angles_and_positions() {
        assert_eq!(position_from_angle(0.0), 512);
        assert_eq!(position_from_angle(FRAC_PI_2), 512 + 307);
        assert_eq!(position_from_angle(-FRAC_PI_2), 512 - 307);
        assert_eq!(position_from_angle(10.0), 512 + 307, "clamped to +90°");
        assert_eq!(position_from_angle(-10.0), 512 - 307, "clamped to -90°");
        assert_eq!(position_from_angle(f64::NAN), 512);
        assert!((angle_from_position(819) - FRAC_PI_2).abs() < 0.3f64.to_radians());
        for p in SAFE_POSITIONS.0..=SAFE_POSITIONS.1 {
            assert_eq!(position_from_angle(angle_from_position(p)), p);
        }
        // 300°/s = 50 rpm = 450 units; never 0 (which means no limit).
        assert_eq!(speed_units(300f64.to_radians()), 450);
        assert_eq!(speed_units(0.0), 1);
        assert_eq!(speed_units(1e9), 1023);
    }

    #[test]
    fn error_bits_in_words() {
        assert_eq!(describe_errors(0), "no error");
        assert_eq!(
            describe_errors(error_bit::OVERLOAD | error_bit::OVERHEATING),
            "overload, overheating"
        );
    }
}
