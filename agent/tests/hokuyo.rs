//! The Hokuyo driver against the SCIP 2.0 emulator, in one process so that both read the same
//! host clock: scans stamped from the sensor's counter within a millisecond of when they were
//! taken, a pulled cable noticed and got over, damaged lines and error statuses survived.

use agent::sense::hokuyo::driver::{Driver, DriverConfig, LaserAddress, LaserEvent};
use agent::sense::hokuyo::emulator::{self, Emulator, EmulatorConfig};
use agent::sense::hokuyo::model::Model;
use agent::sense::hokuyo::scip::Status;
use agent::sense::sim::world::load_world;
use agent::sense::sim::{SimConfig, Simulator};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

fn start_emulator(model: Model) -> (Arc<Emulator>, String) {
    let mut config = SimConfig::default();
    emulator::configure_laser(&mut config, model);
    let world = load_world("arena", &config.robot).expect("the built-in arena loads");
    let sim = Simulator::new(world, config, 3);
    let emulator = emulator::start(
        EmulatorConfig {
            model,
            clock_offset: 0.3,
            clock_drift: 50e-6,
            ..EmulatorConfig::default()
        },
        sim,
    );
    let address = emulator::serve_in_background(Arc::clone(&emulator), "127.0.0.1:0")
        .expect("the emulator listens on loopback")
        .to_string();
    (emulator, address)
}

fn start_driver(address: &str, origin: Instant) -> (Driver, Receiver<(Instant, LaserEvent)>) {
    let (to, events) = channel();
    let config = DriverConfig::new(format!("tcp://{address}").parse().unwrap());
    let driver = Driver::start(config, origin, move |e| {
        to.send((Instant::now(), e)).is_ok()
    });
    (driver, events)
}

#[test]
fn scans_are_stamped_from_the_sensor_clock_and_a_pulled_cable_is_got_over() {
    let (emulator, address) = start_emulator(Model::Utm30lx);
    let origin = emulator.started();
    let mut taken = emulator.subscribe();
    let (_driver, events) = start_driver(&address, origin);

    // When each counter value was truly taken (s since origin).
    let mut truth: HashMap<i64, f64> = HashMap::new();
    let mut drain_truth = |truth: &mut HashMap<i64, f64>| {
        while let Ok(s) = taken.try_recv() {
            truth.insert(s.counter_ms, (s.taken - origin).as_secs_f64());
        }
    };

    // Phase 1: 15 s of scans.
    let mut scans = Vec::new();
    let mut connected = None;
    let until = Instant::now() + Duration::from_secs(15);
    while Instant::now() < until {
        let (_, e) = events
            .recv_timeout(Duration::from_secs(2))
            .expect("the driver reports within 2 s");
        drain_truth(&mut truth);
        match e {
            LaserEvent::Connected { info, clock } => connected = Some((info, clock)),
            LaserEvent::Scan(s) => scans.push(s),
            other => panic!("no fault was played, yet {other:?}"),
        }
    }
    let (info, _) = connected.expect("the driver says it connected");
    assert_eq!(info.parameters, Model::Utm30lx.parameters());
    assert!(
        info.version
            .iter()
            .any(|(k, v)| k == "PROT" && v == "SCIP 2.0")
    );
    // 40 Hz for about 14 s (the handshake takes the first few hundred ms).
    assert!(scans.len() > 500, "{} scans", scans.len());
    assert_eq!(scans[0].scan.ranges.len(), 1081);
    drain_truth(&mut truth);
    let mut worst = 0.0f64;
    for s in scans.iter().filter(|s| s.arrival > 10.0) {
        let t = truth
            .get(&s.counter_ms)
            .expect("every scan the driver has was taken by the emulator");
        worst = worst.max((s.scan.time - t).abs());
    }
    assert!(worst < 1e-3, "stamp error {:.3} ms", worst * 1e3);
    // Returns in the arena: most beams hit a wall within the rated 30 m.
    let last = &scans.last().unwrap().scan;
    let hits = last.ranges.iter().filter(|&&r| r < 30.0).count();
    assert!(hits > 500, "{hits} of 1081 beams returned");

    // Phase 2: the cable is pulled for 3 s.
    let pulled = Instant::now();
    emulator.faults.unplug(Duration::from_secs(3));
    let mut lost_at = None;
    let mut back_at = None;
    let mut after = Vec::new();
    let until = Instant::now() + Duration::from_secs(8);
    while Instant::now() < until {
        let Ok((at, e)) = events.recv_timeout(Duration::from_secs(1)) else {
            continue;
        };
        match e {
            LaserEvent::Lost(why) => {
                lost_at.get_or_insert((at - pulled, why));
            }
            LaserEvent::Connected { .. } => back_at = Some(at - pulled),
            LaserEvent::Scan(s) if back_at.is_some() => after.push(s),
            _ => {}
        }
    }
    let (lost, why) = lost_at.expect("the pulled cable is noticed");
    assert!(
        lost < Duration::from_millis(500),
        "noticed after {lost:?} ({why})"
    );
    let back = back_at.expect("the driver reconnects by itself");
    assert!(
        back >= Duration::from_secs(3) && back < Duration::from_secs(5),
        "back after {back:?}"
    );
    assert!(after.len() > 40, "{} scans after reconnecting", after.len());
    let stamps: Vec<f64> = scans.iter().chain(&after).map(|s| s.scan.time).collect();
    assert!(
        stamps.windows(2).all(|w| w[1] > w[0]),
        "no scan is stamped out of order"
    );

    // Phase 3: damaged lines are counted and skipped; scans go on.
    emulator.faults.damage(3);
    let mut damaged = 0;
    let mut scans_after = 0;
    let until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < until {
        match events.recv_timeout(Duration::from_secs(1)) {
            Ok((_, LaserEvent::Damaged { count, why })) => {
                damaged = count;
                assert!(why.contains("checksum"), "{why}");
            }
            Ok((_, LaserEvent::Scan(_))) => scans_after += 1,
            Ok((_, other)) => panic!("damaged lines only, yet {other:?}"),
            Err(_) => {}
        }
    }
    assert_eq!(damaged, 3);
    assert!(scans_after > 50, "{scans_after} scans after the damage");

    // Phase 4: the stream stalls for 1 s with the link up: the silence is noticed, and
    // scans come again once it ends.
    let stalled = Instant::now();
    emulator.faults.stall(Duration::from_secs(1));
    let mut silent = None;
    let mut resumed = 0;
    let until = Instant::now() + Duration::from_secs(4);
    while Instant::now() < until {
        match events.recv_timeout(Duration::from_secs(1)) {
            Ok((at, LaserEvent::Lost(why))) => {
                silent.get_or_insert((at - stalled, why));
            }
            Ok((_, LaserEvent::Scan(_))) if silent.is_some() => resumed += 1,
            _ => {}
        }
    }
    let (after, why) = silent.expect("a stalled stream is noticed");
    assert!(
        after < Duration::from_millis(500) && why.contains("no data"),
        "noticed after {after:?}: {why}"
    );
    assert!(resumed > 40, "{resumed} scans after the stall");
}

#[test]
fn an_error_status_is_reported_in_words_and_retried() {
    let (emulator, address) = start_emulator(Model::Ust10lx);
    emulator.faults.answer_error(Status(*b"50"));
    let (_driver, events) = start_driver(&address, emulator.started());
    let mut lost = None;
    let mut scans = 0;
    let until = Instant::now() + Duration::from_secs(4);
    while Instant::now() < until && scans < 20 {
        match events.recv_timeout(Duration::from_secs(2)) {
            Ok((_, LaserEvent::Lost(why))) => {
                lost.get_or_insert(why);
            }
            Ok((_, LaserEvent::Scan(_))) => scans += 1,
            Ok(_) => {}
            Err(e) => panic!("the driver went silent: {e}"),
        }
    }
    let why = lost.expect("the error status is reported");
    assert!(why.contains("hardware fault"), "{why}");
    assert_eq!(scans, 20, "the second try streams");
}

#[test]
fn a_bad_address_is_refused_in_words() {
    let e = "usb0".parse::<LaserAddress>().unwrap_err();
    assert!(e.contains("tcp://") && e.contains("serial:"), "{e}");
    assert_eq!(
        "tcp://192.168.0.10".parse::<LaserAddress>(),
        Ok(LaserAddress::Tcp("192.168.0.10:10940".into()))
    );
}

/// A USB sensor appears as a serial device: the emulator behind a pseudo-terminal, the driver
/// on `serial:/dev/pts/N`, scans as over TCP, and a pulled cable got over the same way.
#[cfg(unix)]
#[test]
fn the_serial_path_reads_the_same_scans_through_a_pseudo_terminal() {
    let (emulator, address) = start_emulator(Model::Urg04lx);
    let origin = emulator.started();
    let device = emulator::serve_on_pty(address.parse().unwrap()).expect("a pseudo-terminal");
    let laser = LaserAddress::Serial(device.clone());
    assert_eq!(laser.to_string(), format!("serial:{}", device.display()));
    let mut taken = emulator.subscribe();
    let (to, events) = channel();
    let _driver = Driver::start(DriverConfig::new(laser), origin, move |e| {
        to.send(e).is_ok()
    });
    let mut truth: HashMap<i64, Vec<u32>> = HashMap::new();
    let mut connected = 0;
    let mut matched = 0;
    let mut lost = 0;
    let until = Instant::now() + Duration::from_secs(12);
    let mut pulled = false;
    while Instant::now() < until {
        let Ok(e) = events.recv_timeout(Duration::from_secs(3)) else {
            panic!("the driver said nothing for 3 s on {}", device.display());
        };
        while let Ok(s) = taken.try_recv() {
            truth.insert(s.counter_ms, s.ranges_mm.clone());
        }
        match e {
            LaserEvent::Connected { info, .. } => {
                assert_eq!(info.parameters, Model::Urg04lx.parameters());
                connected += 1;
            }
            LaserEvent::Scan(s) => {
                let Some(ranges) = truth.get(&s.counter_ms) else {
                    continue;
                };
                // Metres on our side, millimetres on the wire: the same readings, none lost.
                assert_eq!(s.scan.ranges.len(), ranges.len());
                for (got, mm) in s.scan.ranges.iter().zip(ranges) {
                    if *mm >= 20 {
                        assert!((f64::from(*got) * 1e3 - f64::from(*mm)).abs() < 0.5);
                    }
                }
                matched += 1;
                if matched == 30 && !pulled {
                    emulator.faults.unplug(Duration::from_secs(1));
                    pulled = true;
                }
            }
            LaserEvent::Lost(_) => lost += 1,
            LaserEvent::Damaged { why, .. } => panic!("a damaged reply on a clean line: {why}"),
        }
    }
    println!(
        "{matched} scans matched over {}, {connected} connections, {lost} losses",
        device.display()
    );
    assert!(matched > 60, "{matched} scans matched");
    assert!(lost >= 1, "the pulled cable was not noticed");
    assert!(connected >= 2, "{connected} connections");
}

/// With intensities asked for, the driver streams `ME` and hands on each reading's intensity:
/// the emulator's, step for step.
#[test]
fn intensities_come_with_the_readings_when_asked_for() {
    let (emulator, address) = start_emulator(Model::Ust10lx);
    let origin = emulator.started();
    let mut taken = emulator.subscribe();
    let (to, events) = channel();
    let mut config = DriverConfig::new(format!("tcp://{address}").parse().unwrap());
    config.intensities = true;
    let _driver = Driver::start(config, origin, move |e| to.send(e).is_ok());
    let mut truth: HashMap<i64, Vec<u32>> = HashMap::new();
    let mut matched = 0;
    let until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < until && matched < 40 {
        let e = events
            .recv_timeout(Duration::from_secs(2))
            .expect("the driver reports within 2 s");
        while let Ok(s) = taken.try_recv() {
            truth.insert(s.counter_ms, s.intensities.clone());
        }
        if let LaserEvent::Scan(s) = e {
            assert_eq!(s.intensities.len(), s.scan.ranges.len());
            if let Some(expected) = truth.get(&s.counter_ms) {
                assert_eq!(&s.intensities, expected);
                matched += 1;
            }
        }
    }
    assert!(matched >= 40, "{matched} scans with intensities matched");
    assert!(truth.values().any(|i| i.iter().any(|&v| v > 0)));
}
