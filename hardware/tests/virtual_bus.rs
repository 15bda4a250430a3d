//! The hardware side end to end over virtual AX-18A buses on
//! pseudo-terminals: the bytes rustypot puts on the wire, scanning, replay
//! of an evolved controller, and every failure a real bus can have.

use pulvinus_common::catalogue::{Caps, ModuleKind};
use pulvinus_common::controller::{Network, NeuronKind};
use pulvinus_common::genome::{Rule, State};
use pulvinus_common::scenario::Scenario;
use pulvinus_common::{BodyPlan, Environment, Genome, develop};
use pulvinus_hardware::bus::{Bus, BusError, BusOptions};
use pulvinus_hardware::protocol::{Packet, SAFE_POSITIONS, address};
use pulvinus_hardware::replay::{ReplayError, ReplayOptions, ServoMap, replay};
use pulvinus_hardware::virtual_bus::{Faults, RunningBus, VirtualBus};
use serialport::{SerialPort, TTYPort};
use std::io::Read;
use std::time::Duration;

fn start(servos: u8, faults: Faults) -> RunningBus {
    RunningBus::start(VirtualBus::new(servos, faults)).expect("a pseudo-terminal")
}

/// Waits (up to 2 s) until the bus has turned torque off on every servo:
/// the last SYNC_WRITE has no reply to wait for.
fn torque_goes_off(bus: &RunningBus, ids: &[u8]) -> bool {
    let deadline = std::time::Instant::now() + Duration::from_secs(2);
    loop {
        if ids
            .iter()
            .all(|&id| !bus.servo(id).unwrap().torque_enabled())
        {
            return true;
        }
        if std::time::Instant::now() > deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn open(bus: &RunningBus) -> Bus {
    Bus::open(bus.path().to_str().unwrap(), BusOptions::default()).expect("open the virtual bus")
}

/// The base, a servo on its flat site, a second servo on its bracket, and
/// a solar panel on top: two joints, one panel. Both servos run sines.
fn two_servo_robot(frequency: f64, amplitude: f64) -> (Genome, BodyPlan) {
    let rule = |face, child| Rule {
        face,
        child,
        orientation: 0,
    };
    let sine = |phase| {
        Some(Network::starting(NeuronKind::Sine {
            amplitude,
            frequency,
            phase,
        }))
    };
    let genome = Genome {
        states: vec![
            State {
                module: ModuleKind::Base,
                rules: vec![rule(1, 1)],
                controller: None,
            },
            State {
                module: ModuleKind::Servo,
                rules: vec![rule(0, 2)],
                controller: sine(0.0),
            },
            State {
                module: ModuleKind::Servo,
                rules: vec![rule(0, 3)],
                controller: sine(0.5),
            },
            State {
                module: ModuleKind::Solar,
                rules: vec![],
                controller: None,
            },
        ],
    };
    let plan = develop(&genome, Environment::Stationary, &Caps::inventory()).unwrap();
    assert_eq!((plan.servo_count(), plan.panels.len()), (2, 1));
    (genome, plan)
}

fn short_scenario() -> Scenario {
    Scenario {
        environment: Environment::Stationary,
        episode_seconds: 1.5,
        ..Scenario::default()
    }
}

#[test]
fn rustypot_puts_the_documented_bytes_on_the_wire() {
    // Our side of a pseudo-terminal reads exactly what the driver writes.
    let (mut wire, client) = TTYPort::pair().unwrap();
    let path = client.name().unwrap();
    let mut port = serialport::new(&path, 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    drop(client);
    wire.set_timeout(Duration::from_millis(200)).unwrap();
    let io = rustypot::DynamixelProtocolHandler::v1();
    let mut sent = |f: &mut dyn FnMut(&mut dyn SerialPort)| {
        f(port.as_mut());
        let mut buffer = [0u8; 64];
        let n = wire.read(&mut buffer).unwrap();
        buffer[..n].to_vec()
    };
    // Nobody answers, so the requests time out; the bytes are what count.
    let ping = sent(&mut |p| {
        let _ = io.ping(p, 1);
    });
    assert_eq!(ping, [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]);
    let read = sent(&mut |p| {
        let _ = io.read(p, 3, address::PRESENT_POSITION, 2);
    });
    assert_eq!(read, [0xFF, 0xFF, 0x03, 0x04, 0x02, 0x24, 0x02, 0xD0]);
    let write = sent(&mut |p| {
        let _ = io.write(p, 2, address::TORQUE_ENABLE, &[1]);
    });
    assert_eq!(write, [0xFF, 0xFF, 0x02, 0x04, 0x03, 0x18, 0x01, 0xDD]);
    let sync = sent(&mut |p| {
        io.sync_write(
            p,
            &[0, 1, 2, 3],
            address::GOAL_POSITION,
            &[
                vec![0x10, 0x00, 0x50, 0x01],
                vec![0x20, 0x02, 0x60, 0x03],
                vec![0x30, 0x00, 0x70, 0x01],
                vec![0x20, 0x02, 0x80, 0x03],
            ],
        )
        .unwrap();
    });
    let ours = Packet::sync_write(
        address::GOAL_POSITION,
        &[
            (0, vec![0x10, 0x00, 0x50, 0x01]),
            (1, vec![0x20, 0x02, 0x60, 0x03]),
            (2, vec![0x30, 0x00, 0x70, 0x01]),
            (3, vec![0x20, 0x02, 0x80, 0x03]),
        ],
    )
    .unwrap()
    .encode()
    .unwrap();
    assert_eq!(sync, ours);
    assert_eq!(*sync.last().unwrap(), 0x12, "the e-Manual's checksum");
}

#[test]
fn scan_finds_exactly_the_configured_servos() {
    let virtual_bus = start(4, Faults::default());
    let mut bus = open(&virtual_bus);
    let found = bus.scan(1..=8).unwrap();
    let ids: Vec<u8> = found.iter().map(|s| s.id).collect();
    assert_eq!(ids, [1, 2, 3, 4]);
    assert!(found.iter().all(|s| s.model == 18 && s.position == 512));
}

#[test]
fn replay_tracks_slow_targets_and_records_forward_kinematics() {
    // ω = 1 rad/s, amplitude 0.5: after the first steps the targets move
    // ≤ 2.3° per 50 ms step, well inside the 15° a servo at 300 °/s covers
    // in one step. So each measured angle is the previous step's target,
    // less what the speed limit leaves undone, to within the position
    // quantum and timing (5° is 17 ms at full speed).
    let (_, plan) = two_servo_robot(0.4, 0.5);
    let scenario = short_scenario();
    let virtual_bus = start(2, Faults::default());
    let mut bus = open(&virtual_bus);
    let result = replay(
        &mut bus,
        &plan,
        &scenario,
        &ServoMap::identity(2),
        &ReplayOptions::default(),
    )
    .unwrap();
    let steps = &result.trace.steps;
    assert_eq!(steps.len(), scenario.steps());
    let reach = 300f64.to_radians() * scenario.control_period;
    let mut worst = 0.0f64;
    for w in steps.windows(2) {
        for j in 0..2 {
            let undone = ((w[0].targets[j] - w[0].angles[j]).abs() - reach).max(0.0);
            let error = (w[1].angles[j] - w[0].targets[j]).abs() - undone;
            worst = worst.max(error);
        }
    }
    assert!(worst.to_degrees() < 5.0, "tracking error {worst} rad");
    let settled = steps[steps.len() / 2..]
        .windows(2)
        .flat_map(|w| (0..2).map(move |j| (w[1].angles[j] - w[0].targets[j]).abs()))
        .fold(0.0f64, f64::max);
    assert!(
        settled.to_degrees() < 5.0,
        "steady tracking error {settled} rad"
    );
    assert!(
        steps.iter().any(|s| s.targets[0].abs() > 0.3),
        "the targets really moved"
    );
    for s in steps {
        let fk = plan.panel_normals(&s.angles);
        for (a, b) in fk.iter().zip(&s.panel_normals) {
            assert!((a - nalgebra::Vector3::from(*b)).norm() < 1e-12);
        }
    }
    assert!(
        result.evaluation.energy > 0.0 && result.evaluation.light > 0.0,
        "{:?}",
        result.evaluation
    );
    assert!(
        torque_goes_off(&virtual_bus, &[1, 2]),
        "torque off after the run"
    );
    for id in 1..=2 {
        let servo = virtual_bus.servo(id).unwrap();
        let (low, high) = servo.goal_range();
        assert!(low >= SAFE_POSITIONS.0 && high <= SAFE_POSITIONS.1);
    }
}

#[test]
fn fast_targets_are_limited_to_the_speed_cap_and_safe_range() {
    // Full amplitude, fast: targets swing ±90° faster than the servos can
    // follow at a 60 °/s cap, so each step moves at most 3° plus timing.
    let (_, plan) = two_servo_robot(1.0, 1.0);
    let virtual_bus = start(2, Faults::default());
    let options = BusOptions {
        max_speed: 60f64.to_radians(),
        ..BusOptions::default()
    };
    let mut bus = Bus::open(virtual_bus.path().to_str().unwrap(), options).unwrap();
    let result = replay(
        &mut bus,
        &plan,
        &short_scenario(),
        &ServoMap::identity(2),
        &ReplayOptions::default(),
    )
    .unwrap();
    let steps = &result.trace.steps;
    let fastest = steps
        .windows(2)
        .flat_map(|w| (0..2).map(move |j| (w[1].angles[j] - w[0].angles[j]).abs()))
        .fold(0.0f64, f64::max);
    // 60 °/s for 50 ms is 3°; allow for a late step.
    assert!(
        fastest.to_degrees() < 6.0,
        "moved {fastest} rad in one step"
    );
    let target_gap = steps
        .windows(2)
        .flat_map(|w| (0..2).map(move |j| (w[1].angles[j] - w[0].targets[j]).abs()))
        .fold(0.0f64, f64::max);
    assert!(
        target_gap.to_degrees() > 10.0,
        "the cap really held it back"
    );
    for id in 1..=2 {
        let (low, high) = virtual_bus.servo(id).unwrap().goal_range();
        assert!(low >= SAFE_POSITIONS.0 && high <= SAFE_POSITIONS.1);
    }
}

/// Replays the slow two-servo robot on a bus of `servos` servos that
/// plays `faults`; the run must fail. Returns the bus and the error.
fn failed_replay(servos: u8, faults: Faults) -> (RunningBus, ReplayError) {
    let (_, plan) = two_servo_robot(0.4, 0.5);
    let virtual_bus = start(servos, faults);
    let mut bus = open(&virtual_bus);
    let err = replay(
        &mut bus,
        &plan,
        &short_scenario(),
        &ServoMap::identity(2),
        &ReplayOptions::default(),
    )
    .unwrap_err();
    (virtual_bus, err)
}

#[test]
fn a_bus_missing_a_servo_is_refused_before_anything_moves() {
    let (virtual_bus, err) = failed_replay(1, Faults::default());
    let text = err.to_string();
    assert!(text.contains("[2] did not answer"), "{text}");
    let servo = virtual_bus.servo(1).unwrap();
    assert!(!servo.torque_enabled());
    assert_eq!(servo.goal_range(), (512, 512), "nothing was commanded");
}

#[test]
fn corrupt_replies_fail_with_a_named_error_and_torque_off() {
    // Replies turn corrupt once the run is under way.
    let (virtual_bus, err) = failed_replay(
        2,
        Faults {
            corrupt_after: Some(40),
            ..Faults::default()
        },
    );
    assert!(
        matches!(err, ReplayError::Bus(BusError::Corrupt { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("corrupt packet"), "{err}");
    assert!(torque_goes_off(&virtual_bus, &[1, 2]));
}

#[test]
fn a_servo_that_stops_answering_fails_the_run_with_torque_off() {
    let (virtual_bus, err) = failed_replay(
        2,
        Faults {
            silent_after: Some((2, 40)),
            ..Faults::default()
        },
    );
    match &err {
        ReplayError::Bus(BusError::NoReply { id, attempts, .. }) => {
            assert_eq!((*id, *attempts), (2, 3));
        }
        other => panic!("expected servo 2 to stop answering, got {other}"),
    }
    assert!(torque_goes_off(&virtual_bus, &[1, 2]));
}

#[test]
fn the_port_closing_mid_run_is_named() {
    let (virtual_bus, err) = failed_replay(
        2,
        Faults {
            close_after: Some(40),
            ..Faults::default()
        },
    );
    assert!(
        matches!(err, ReplayError::Bus(BusError::PortGone { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("is gone"), "{err}");
    assert!(!virtual_bus.is_running());
}

#[test]
fn dropping_the_bus_turns_torque_off() {
    let virtual_bus = start(2, Faults::default());
    {
        let mut bus = open(&virtual_bus);
        bus.set_torque(&[1, 2], true).unwrap();
        bus.move_to(&[1, 2], &[0.2, -0.2], 1.0).unwrap();
        // Make sure the bus has taken the packets before looking.
        bus.present_position(1).unwrap();
        assert!(virtual_bus.servo(1).unwrap().torque_enabled());
    }
    assert!(torque_goes_off(&virtual_bus, &[1, 2]));
}

#[test]
fn servo_error_bits_are_reported_by_name() {
    let virtual_bus = start(1, Faults::default());
    let mut bus = open(&virtual_bus);
    let err = bus
        .write(
            1,
            address::GOAL_POSITION,
            &2000u16.to_le_bytes(),
            "WRITE goal",
        )
        .unwrap_err();
    assert!(err.to_string().contains("range error"), "{err}");
    let err = bus
        .read(1, address::PRESENT_POSITION, 20, "READ past the table")
        .unwrap_err();
    assert!(
        err.to_string().contains("servo 1 reports range error"),
        "{err}"
    );
}

/// A robot with a flower is refused before anything moves: its petals'
/// actuator is not a Dynamixel on the bus.
#[test]
fn a_robot_with_a_flower_is_refused_and_nothing_moves() {
    let genome = Genome::flower_on_base(1.0);
    let plan = develop(&genome, Environment::Stationary, &Caps::inventory()).unwrap();
    let virtual_bus = start(1, Faults::default());
    let mut bus = open(&virtual_bus);
    let refused = replay(
        &mut bus,
        &plan,
        &short_scenario(),
        &ServoMap::identity(0),
        &ReplayOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(refused, ReplayError::Flowers { flowers: 1 }),
        "{refused}"
    );
    assert!(refused.to_string().contains("not a Dynamixel"), "{refused}");
    assert!(!virtual_bus.servo(1).unwrap().torque_enabled());
}
