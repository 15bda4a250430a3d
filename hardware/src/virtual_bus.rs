//! A virtual AX-18A bus: N servos behind a pseudo-terminal, for tests and
//! demos on a machine with no servos.
//!
//! Each servo keeps the AX-18A's 50-byte control table with its factory
//! defaults and answers PING, READ, WRITE, REG_WRITE, ACTION, RESET and
//! SYNC_WRITE as protocol 1.0 says: status packets after the return delay
//! time, none to the broadcast ID, as few as the status return level asks,
//! and the error bits for a bad checksum (checksum), an unknown instruction
//! or an ACTION with nothing registered (instruction), a value out of range
//! or a write to a read-only address (range), and a goal outside the angle
//! limits (angle limit). With torque on, the present position approaches
//! the goal at the moving speed, capped at the no-load 97 rpm (moving
//! speed 0 means that cap); present speed follows, and present load is a
//! nominal figure (a fixed fraction while moving, not a physical model).
//! Writing a goal position turns torque on, as on the real servo.
//!
//! [`Faults`] make the bus misbehave on purpose (corrupt replies, a servo
//! that falls silent, the port closing), so that failure handling can be
//! tested and rehearsed.

use crate::protocol::{
    AX18A_MODEL, BROADCAST_ID, Decoder, FrameError, NO_LOAD_RPM, Packet, RPM_PER_SPEED_UNIT,
    UNITS_PER_DEGREE, address, error_bit, instruction,
};
use serialport::{SerialPort, TTYPort};
use std::collections::BTreeMap;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Ways the bus can be told to fail, counted in instruction packets the
/// bus has received.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    /// Every reply after this many packets has a wrong checksum.
    pub corrupt_after: Option<u64>,
    /// This servo stops answering after this many packets: (ID, packets).
    pub silent_after: Option<(u8, u64)>,
    /// The bus closes its end of the port after this many packets.
    pub close_after: Option<u64>,
}

/// One virtual AX-18A.
#[derive(Clone, Debug)]
pub struct VirtualServo {
    table: [u8; address::TABLE_LENGTH],
    /// Present position, in position units, kept fractional between reads.
    position: f64,
    /// A REG_WRITE waiting for ACTION: start address and data.
    registered: Option<(u8, Vec<u8>)>,
    updated: Duration,
    /// The lowest and highest goal position it was ever given.
    goal_range: (u16, u16),
}

/// Registers a WRITE may not touch.
fn read_only(addr: usize) -> bool {
    matches!(addr, 0..=2 | 36..=46)
}

impl VirtualServo {
    /// A servo with factory settings, the given ID, at `position`.
    pub fn new(id: u8, position: u16) -> Self {
        let mut table = [0u8; address::TABLE_LENGTH];
        let mut put16 = |a: u8, v: u16| {
            table[a as usize..a as usize + 2].copy_from_slice(&v.to_le_bytes());
        };
        put16(address::MODEL_NUMBER, AX18A_MODEL);
        put16(address::CW_ANGLE_LIMIT, 0);
        put16(address::CCW_ANGLE_LIMIT, 1023);
        put16(address::MAX_TORQUE, 1023);
        put16(address::CW_COMPLIANCE_MARGIN, 0x0101);
        put16(address::CW_COMPLIANCE_SLOPE, 0x2020);
        put16(address::GOAL_POSITION, position);
        put16(address::TORQUE_LIMIT, 1023);
        put16(address::PRESENT_POSITION, position);
        put16(address::PUNCH, 32);
        table[address::FIRMWARE_VERSION as usize] = 41;
        table[address::ID as usize] = id;
        table[address::BAUD_RATE as usize] = 1;
        table[address::RETURN_DELAY_TIME as usize] = 250;
        table[address::TEMPERATURE_LIMIT as usize] = 75;
        table[address::MIN_VOLTAGE as usize] = 60;
        table[address::MAX_VOLTAGE as usize] = 140;
        table[address::STATUS_RETURN_LEVEL as usize] = 2;
        table[address::ALARM_LED as usize] = 36;
        table[address::SHUTDOWN as usize] = 36;
        table[address::PRESENT_VOLTAGE as usize] = 120;
        table[address::PRESENT_TEMPERATURE as usize] = 32;
        VirtualServo {
            table,
            position: position as f64,
            registered: None,
            updated: Duration::ZERO,
            goal_range: (position, position),
        }
    }

    pub fn id(&self) -> u8 {
        self.table[address::ID as usize]
    }

    fn get16(&self, a: u8) -> u16 {
        u16::from_le_bytes([self.table[a as usize], self.table[a as usize + 1]])
    }

    fn put16(&mut self, a: u8, v: u16) {
        self.table[a as usize..a as usize + 2].copy_from_slice(&v.to_le_bytes());
    }

    pub fn present_position(&self) -> u16 {
        self.get16(address::PRESENT_POSITION)
    }

    pub fn goal_position(&self) -> u16 {
        self.get16(address::GOAL_POSITION)
    }

    /// The lowest and highest goal position it was ever given.
    pub fn goal_range(&self) -> (u16, u16) {
        self.goal_range
    }

    pub fn torque_enabled(&self) -> bool {
        self.table[address::TORQUE_ENABLE as usize] != 0
    }

    /// The speed it moves at toward its goal, position units per second.
    pub fn speed_limit(&self) -> f64 {
        let units = self.get16(address::MOVING_SPEED) & 0x3FF;
        let rpm = if units == 0 {
            NO_LOAD_RPM
        } else {
            (units as f64 * RPM_PER_SPEED_UNIT).min(NO_LOAD_RPM)
        };
        rpm * 6.0 * UNITS_PER_DEGREE
    }

    /// Moves the servo on to time `now` (since the bus started).
    pub fn advance(&mut self, now: Duration) {
        let elapsed = now.saturating_sub(self.updated).as_secs_f64();
        self.updated = now;
        let goal = self.goal_position() as f64;
        let (mut speed, mut load) = (0u16, 0u16);
        if self.torque_enabled() && elapsed > 0.0 {
            let reach = self.speed_limit() * elapsed;
            let gap = goal - self.position;
            let step = gap.clamp(-reach, reach);
            self.position += step;
            if step != 0.0 {
                let rpm = (step.abs() / elapsed) / (6.0 * UNITS_PER_DEGREE);
                let ccw = step > 0.0;
                speed = ((rpm / RPM_PER_SPEED_UNIT).round() as u16).min(1023)
                    | if ccw { 0 } else { 1 << 10 };
                load = 200 | if ccw { 0 } else { 1 << 10 };
            }
        }
        let present = self.position.round().clamp(0.0, 1023.0) as u16;
        self.put16(address::PRESENT_POSITION, present);
        self.put16(address::PRESENT_SPEED, speed);
        self.put16(address::PRESENT_LOAD, load);
        self.table[address::MOVING as usize] = (present != self.goal_position()) as u8;
    }

    /// Applies a write of `data` at `start`, all or nothing; the error bits.
    fn write(&mut self, start: u8, data: &[u8]) -> u8 {
        let start = start as usize;
        let end = start + data.len();
        if data.is_empty() || end > address::TABLE_LENGTH || (start..end).any(read_only) {
            return error_bit::RANGE;
        }
        let mut table = self.table;
        table[start..end].copy_from_slice(data);
        let word = |a: u8| u16::from_le_bytes([table[a as usize], table[a as usize + 1]]);
        let touched = |a: u8, len: usize| (a as usize) < end && start < a as usize + len;
        let mut errors = 0;
        let words = [
            address::CW_ANGLE_LIMIT,
            address::CCW_ANGLE_LIMIT,
            address::MAX_TORQUE,
            address::GOAL_POSITION,
            address::MOVING_SPEED,
            address::TORQUE_LIMIT,
            address::PUNCH,
        ];
        for a in words {
            if touched(a, 2) && word(a) > 1023 {
                errors |= error_bit::RANGE;
            }
        }
        let bytes = [
            (address::ID, 253),
            (address::RETURN_DELAY_TIME, 254),
            (address::TEMPERATURE_LIMIT, 150),
            (address::STATUS_RETURN_LEVEL, 2),
            (address::TORQUE_ENABLE, 1),
            (address::LED, 1),
            (address::LOCK, 1),
        ];
        for (a, max) in bytes {
            if touched(a, 1) && table[a as usize] > max {
                errors |= error_bit::RANGE;
            }
        }
        if errors != 0 {
            return errors;
        }
        if touched(address::GOAL_POSITION, 2) {
            let (cw, ccw) = (
                word(address::CW_ANGLE_LIMIT),
                word(address::CCW_ANGLE_LIMIT),
            );
            let goal = word(address::GOAL_POSITION);
            if goal < cw || goal > ccw {
                // The real servo flags the goal and holds it at the limit.
                errors |= error_bit::ANGLE_LIMIT;
                let held = goal.clamp(cw, ccw.max(cw));
                table[address::GOAL_POSITION as usize..address::GOAL_POSITION as usize + 2]
                    .copy_from_slice(&held.to_le_bytes());
            }
            table[address::TORQUE_ENABLE as usize] = 1;
        }
        self.table = table;
        let goal = self.goal_position();
        self.goal_range = (self.goal_range.0.min(goal), self.goal_range.1.max(goal));
        errors
    }

    /// Answers one instruction addressed to it (or to all): the status
    /// packet's error byte and parameters, or None when it stays silent.
    pub fn handle(&mut self, packet: &Packet, now: Duration) -> Option<(u8, Vec<u8>)> {
        self.advance(now);
        let level = self.table[address::STATUS_RETURN_LEVEL as usize];
        let broadcast = packet.id == BROADCAST_ID;
        let p = &packet.params;
        let (errors, params, replies) = match packet.code {
            instruction::PING => (0, vec![], true),
            instruction::READ => {
                if p.len() != 2 {
                    (error_bit::INSTRUCTION, vec![], true)
                } else {
                    let (start, len) = (p[0] as usize, p[1] as usize);
                    if len == 0 || start + len > address::TABLE_LENGTH {
                        (error_bit::RANGE, vec![], true)
                    } else {
                        (0, self.table[start..start + len].to_vec(), true)
                    }
                }
            }
            instruction::WRITE => match p.split_first() {
                Some((&start, data)) => (self.write(start, data), vec![], level >= 2),
                None => (error_bit::INSTRUCTION, vec![], level >= 2),
            },
            instruction::REG_WRITE => match p.split_first() {
                Some((&start, data)) => {
                    self.registered = Some((start, data.to_vec()));
                    self.table[address::REGISTERED as usize] = 1;
                    (0, vec![], level >= 2)
                }
                None => (error_bit::INSTRUCTION, vec![], level >= 2),
            },
            instruction::ACTION => match self.registered.take() {
                Some((start, data)) => {
                    self.table[address::REGISTERED as usize] = 0;
                    (self.write(start, &data), vec![], level >= 2)
                }
                None => (error_bit::INSTRUCTION, vec![], level >= 2),
            },
            instruction::RESET => {
                let position = self.present_position();
                *self = VirtualServo::new(1, position);
                self.updated = now;
                (0, vec![], level >= 2)
            }
            _ => (error_bit::INSTRUCTION, vec![], true),
        };
        self.advance(now);
        let replies = packet.code == instruction::PING || replies && level >= 1;
        (replies && !broadcast).then_some((errors, params))
    }
}

/// The servos on the bus and the faults it plays.
pub struct VirtualBus {
    servos: BTreeMap<u8, VirtualServo>,
    faults: Faults,
    decoder: Decoder,
    packets: u64,
    started: Instant,
}

/// What the bus does after handling some bytes.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Response {
    /// Status packets to send, each after its servo's return delay (µs).
    pub replies: Vec<(Duration, Vec<u8>)>,
    /// The bus is to close its port now (a fault).
    pub close: bool,
}

impl VirtualBus {
    /// `count` servos with IDs 1..=count, centred.
    pub fn new(count: u8, faults: Faults) -> Self {
        let servos = (1..=count)
            .map(|id| (id, VirtualServo::new(id, crate::protocol::CENTRE)))
            .collect();
        VirtualBus {
            servos,
            faults,
            decoder: Decoder::default(),
            packets: 0,
            started: Instant::now(),
        }
    }

    pub fn servo(&self, id: u8) -> Option<&VirtualServo> {
        self.servos.get(&id)
    }

    /// Instruction packets received so far (bad ones included).
    pub fn packets(&self) -> u64 {
        self.packets
    }

    /// Feeds bytes from the wire at time `now`; returns what to send back.
    pub fn receive(&mut self, bytes: &[u8], now: Duration) -> Response {
        self.decoder.push(bytes);
        let mut response = Response::default();
        while let Some(frame) = self.decoder.next_packet() {
            self.packets += 1;
            if self.faults.close_after.is_some_and(|k| self.packets > k) {
                response.close = true;
                return response;
            }
            let silent = self
                .faults
                .silent_after
                .filter(|&(_, k)| self.packets > k)
                .map(|(id, _)| id);
            let corrupt = self.faults.corrupt_after.is_some_and(|k| self.packets > k);
            let mut answer = |servo: &VirtualServo, errors: u8, params: Vec<u8>| {
                if silent == Some(servo.id()) {
                    return;
                }
                let delay = Duration::from_micros(
                    2 * servo.table[address::RETURN_DELAY_TIME as usize] as u64,
                );
                let mut bytes = Packet::new(servo.id(), errors, params)
                    .encode()
                    .expect("status packets are short");
                if corrupt {
                    *bytes.last_mut().expect("non-empty") ^= 0xA5;
                }
                response.replies.push((delay, bytes));
            };
            match frame {
                Err(FrameError::Checksum { id, .. }) => {
                    // The addressed servo answers with the checksum bit.
                    if let Some(servo) = self.servos.get_mut(&id) {
                        servo.advance(now);
                        answer(servo, error_bit::CHECKSUM, vec![]);
                    }
                }
                Ok(packet) if packet.code == instruction::SYNC_WRITE => {
                    self.sync_write(&packet.params, now);
                }
                Ok(packet) if packet.id == BROADCAST_ID => {
                    for servo in self.servos.values_mut() {
                        servo.handle(&packet, now);
                    }
                    self.rekey();
                }
                Ok(packet) => {
                    if let Some(servo) = self.servos.get_mut(&packet.id) {
                        if let Some((errors, params)) = servo.handle(&packet, now) {
                            answer(servo, errors, params);
                        }
                        self.rekey();
                    }
                }
            }
        }
        response
    }

    /// SYNC_WRITE: `address, length, (id, data[length])…`; no replies.
    fn sync_write(&mut self, params: &[u8], now: Duration) {
        let [start, length, entries @ ..] = params else {
            return;
        };
        let stride = *length as usize + 1;
        if *length == 0 || entries.len() % stride != 0 {
            return;
        }
        for entry in entries.chunks(stride) {
            if let Some(servo) = self.servos.get_mut(&entry[0]) {
                servo.advance(now);
                servo.write(*start, &entry[1..]);
                servo.advance(now);
            }
        }
    }

    /// Files servos under their IDs again after a write to the ID register.
    fn rekey(&mut self) {
        if self.servos.iter().all(|(id, s)| *id == s.id()) {
            return;
        }
        let servos = std::mem::take(&mut self.servos);
        self.servos = servos.into_values().map(|s| (s.id(), s)).collect();
    }

    /// Time since the bus started: the clock servos move by.
    pub fn now(&self) -> Duration {
        self.started.elapsed()
    }

    /// Serves the bus on the master side of a pseudo-terminal until `stop`
    /// is set or a fault closes it. While no program has the other side
    /// open the master reads fail with EIO; the bus waits.
    pub fn serve(bus: &Mutex<VirtualBus>, mut port: TTYPort, stop: &AtomicBool) -> io::Result<()> {
        port.set_timeout(Duration::from_millis(20))?;
        let mut buffer = [0u8; 512];
        while !stop.load(Ordering::Relaxed) {
            match port.read(&mut buffer) {
                Ok(0) => std::thread::sleep(Duration::from_millis(5)),
                Ok(n) => {
                    let response = {
                        let mut bus = bus.lock().unwrap_or_else(|e| e.into_inner());
                        let now = bus.now();
                        bus.receive(&buffer[..n], now)
                    };
                    for (delay, bytes) in response.replies {
                        std::thread::sleep(delay);
                        port.write_all(&bytes)?;
                    }
                    if response.close {
                        tracing::info!("virtual bus closing its port (fault)");
                        return Ok(());
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(_) => std::thread::sleep(Duration::from_millis(10)),
            }
        }
        Ok(())
    }
}

/// A virtual bus running on its own thread.
pub struct RunningBus {
    path: PathBuf,
    bus: Arc<Mutex<VirtualBus>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<()>>>,
}

impl RunningBus {
    /// Opens a pseudo-terminal and serves `bus` on it.
    pub fn start(bus: VirtualBus) -> io::Result<Self> {
        let (master, slave) = TTYPort::pair().map_err(io::Error::other)?;
        let path = PathBuf::from(
            slave
                .name()
                .ok_or_else(|| io::Error::other("pseudo-terminal without a name"))?,
        );
        // Programs open the slave side by its path; the bus holds only the
        // master side.
        drop(slave);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let bus = Arc::new(Mutex::new(bus));
        let served = bus.clone();
        let thread = std::thread::Builder::new()
            .name("virtual-bus".into())
            .spawn(move || VirtualBus::serve(&served, master, &flag))?;
        Ok(RunningBus {
            path,
            bus,
            stop,
            thread: Some(thread),
        })
    }

    /// The path programs open, e.g. /dev/pts/3.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A copy of servo `id` as it is now.
    pub fn servo(&self, id: u8) -> Option<VirtualServo> {
        let bus = self.bus.lock().unwrap_or_else(|e| e.into_inner());
        bus.servo(id).cloned()
    }

    /// Whether the bus still serves (a close fault ends it).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops serving and closes the port.
    pub fn stop(mut self) -> io::Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> io::Result<()> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| io::Error::other("virtual bus thread panicked"))?,
            None => Ok(()),
        }
    }
}

impl Drop for RunningBus {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ask(bus: &mut VirtualBus, packet: Packet, now: f64) -> Vec<Packet> {
        let response = bus.receive(&packet.encode().unwrap(), Duration::from_secs_f64(now));
        let mut d = Decoder::default();
        for (_, bytes) in response.replies {
            d.push(&bytes);
        }
        std::iter::from_fn(|| d.next_packet().map(|p| p.unwrap())).collect()
    }

    #[test]
    fn answers_as_ax18a_servos() {
        let mut bus = VirtualBus::new(3, Faults::default());
        assert_eq!(
            ask(&mut bus, Packet::ping(2), 0.0),
            [Packet::new(2, 0, vec![])]
        );
        assert!(ask(&mut bus, Packet::ping(4), 0.0).is_empty());
        assert!(ask(&mut bus, Packet::ping(BROADCAST_ID), 0.0).is_empty());
        assert_eq!(
            ask(&mut bus, Packet::read(3, address::MODEL_NUMBER, 2), 0.0),
            [Packet::new(3, 0, vec![18, 0])]
        );
        assert_eq!(
            ask(&mut bus, Packet::read(1, address::PRESENT_POSITION, 2), 0.0),
            [Packet::new(1, 0, vec![0x00, 0x02])]
        );
    }

    #[test]
    fn goals_are_approached_at_the_moving_speed() {
        let mut bus = VirtualBus::new(1, Faults::default());
        // 100 units/s·… : speed 300 units = 33.3 rpm = 200 °/s = 682.7 units/s.
        let speed = 300u16.to_le_bytes();
        ask(
            &mut bus,
            Packet::write(1, address::MOVING_SPEED, &speed),
            0.0,
        );
        let goal = 812u16.to_le_bytes();
        let reply = ask(
            &mut bus,
            Packet::write(1, address::GOAL_POSITION, &goal),
            0.0,
        );
        assert_eq!(reply, [Packet::new(1, 0, vec![])]);
        assert!(
            bus.servo(1).unwrap().torque_enabled(),
            "goal turns torque on"
        );
        let at = |bus: &mut VirtualBus, t: f64| {
            let r = ask(bus, Packet::read(1, address::PRESENT_POSITION, 2), t);
            u16::from_le_bytes([r[0].params[0], r[0].params[1]])
        };
        let expected = 512.0 + 300.0 * 0.111 * 6.0 * UNITS_PER_DEGREE * 0.2;
        assert!((at(&mut bus, 0.2) as f64 - expected).abs() <= 1.0);
        assert_eq!(at(&mut bus, 2.0), 812, "reaches and holds the goal");
        let moving = ask(&mut bus, Packet::read(1, address::MOVING, 1), 2.1);
        assert_eq!(moving[0].params, [0]);
    }

    #[test]
    fn speed_zero_is_the_no_load_maximum() {
        let mut servo = VirtualServo::new(1, 512);
        assert!((servo.speed_limit() - 97.0 * 6.0 * UNITS_PER_DEGREE).abs() < 1e-9);
        servo.write(address::MOVING_SPEED, &1023u16.to_le_bytes());
        assert!((servo.speed_limit() - 97.0 * 6.0 * UNITS_PER_DEGREE).abs() < 1e-9);
    }

    #[test]
    fn error_bits_for_bad_requests() {
        let mut bus = VirtualBus::new(2, Faults::default());
        let range = ask(
            &mut bus,
            Packet::write(1, address::GOAL_POSITION, &2000u16.to_le_bytes()),
            0.0,
        );
        assert_eq!(range[0].code, error_bit::RANGE);
        assert_eq!(bus.servo(1).unwrap().goal_position(), 512, "not applied");
        let read_only = ask(
            &mut bus,
            Packet::write(1, address::PRESENT_POSITION, &[0, 0]),
            0.0,
        );
        assert_eq!(read_only[0].code, error_bit::RANGE);
        let past_end = ask(&mut bus, Packet::read(1, 48, 4), 0.0);
        assert_eq!(past_end[0].code, error_bit::RANGE);
        let unknown = ask(&mut bus, Packet::new(2, 0x42, vec![]), 0.0);
        assert_eq!(unknown[0].code, error_bit::INSTRUCTION);
        let action = ask(&mut bus, Packet::new(2, instruction::ACTION, vec![]), 0.0);
        assert_eq!(action[0].code, error_bit::INSTRUCTION);
        // Angle limits 300..700: a goal of 800 is flagged and held at 700.
        ask(
            &mut bus,
            Packet::write(2, address::CW_ANGLE_LIMIT, &[44, 1, 188, 2]),
            0.0,
        );
        let limit = ask(
            &mut bus,
            Packet::write(2, address::GOAL_POSITION, &800u16.to_le_bytes()),
            0.0,
        );
        assert_eq!(limit[0].code, error_bit::ANGLE_LIMIT);
        assert_eq!(bus.servo(2).unwrap().goal_position(), 700);
        // A corrupted packet gets the checksum bit.
        let mut bytes = Packet::ping(2).encode().unwrap();
        *bytes.last_mut().unwrap() ^= 1;
        let response = bus.receive(&bytes, Duration::ZERO);
        let mut d = Decoder::default();
        d.push(&response.replies[0].1);
        assert_eq!(d.next_packet().unwrap().unwrap().code, error_bit::CHECKSUM);
    }

    #[test]
    fn sync_write_sets_every_listed_servo_without_replies() {
        let mut bus = VirtualBus::new(3, Faults::default());
        let entries = vec![(1, vec![0x00, 0x01, 100, 0]), (3, vec![0x00, 0x03, 100, 0])];
        let packet = Packet::sync_write(address::GOAL_POSITION, &entries).unwrap();
        let response = bus.receive(&packet.encode().unwrap(), Duration::ZERO);
        assert!(response.replies.is_empty());
        assert_eq!(bus.servo(1).unwrap().goal_position(), 256);
        assert_eq!(bus.servo(2).unwrap().goal_position(), 512);
        assert_eq!(bus.servo(3).unwrap().goal_position(), 768);
    }

    #[test]
    fn reg_write_waits_for_action_and_status_level_silences() {
        let mut bus = VirtualBus::new(1, Faults::default());
        let reg = Packet::new(
            1,
            instruction::REG_WRITE,
            vec![address::GOAL_POSITION, 0, 1],
        );
        ask(&mut bus, reg, 0.0);
        assert_eq!(bus.servo(1).unwrap().goal_position(), 512);
        ask(
            &mut bus,
            Packet::new(BROADCAST_ID, instruction::ACTION, vec![]),
            0.0,
        );
        assert_eq!(bus.servo(1).unwrap().goal_position(), 256);
        // Status return level 1: only reads (and pings) are answered.
        ask(
            &mut bus,
            Packet::write(1, address::STATUS_RETURN_LEVEL, &[1]),
            0.0,
        );
        assert!(ask(&mut bus, Packet::write(1, address::LED, &[1]), 0.0).is_empty());
        assert_eq!(
            ask(&mut bus, Packet::read(1, address::LED, 1), 0.0)[0].params,
            [1]
        );
    }

    #[test]
    fn faults_play_as_configured() {
        let faults = Faults {
            corrupt_after: Some(1),
            silent_after: Some((2, 0)),
            close_after: Some(3),
        };
        let mut bus = VirtualBus::new(2, faults);
        let first = bus.receive(&Packet::ping(1).encode().unwrap(), Duration::ZERO);
        let mut d = Decoder::default();
        d.push(&first.replies[0].1);
        assert!(d.next_packet().unwrap().is_ok());
        let second = bus.receive(&Packet::ping(1).encode().unwrap(), Duration::ZERO);
        d.push(&second.replies[0].1);
        assert!(d.next_packet().unwrap().is_err(), "corrupted from packet 2");
        let silent = bus.receive(&Packet::ping(2).encode().unwrap(), Duration::ZERO);
        assert!(silent.replies.is_empty());
        let closed = bus.receive(&Packet::ping(1).encode().unwrap(), Duration::ZERO);
        assert!(closed.close);
    }
}
