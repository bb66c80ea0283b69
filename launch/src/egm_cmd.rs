//! `snapcell egm-robot`: the simulated EGM controller on UDP (`egm::sim_robot`).

use std::process::ExitCode;
use std::sync::atomic::Ordering;

use egm::controller::ServoParams;
use egm::faults::FaultSchedule;
use egm::sim_robot::{Options, SimError, SimRobot};

use crate::cli::EgmRobotArgs;

/// Runs the simulated controller until --duration or Ctrl-C and prints its
/// counters.
pub fn run(a: EgmRobotArgs) -> ExitCode {
    let mut faults = match FaultSchedule::parse(&a.faults) {
        Ok(f) => f,
        Err(e) => return crate::usage(&format!("--faults: {e}")),
    };
    if let Some(path) = &a.faults_file {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) => return crate::usage(&format!("--faults-file {}: {e}", path.display())),
        };
        match FaultSchedule::from_toml(&text) {
            Ok(f) => faults.faults.extend(f.faults),
            Err(e) => return crate::usage(&format!("--faults-file {}: {e}", path.display())),
        }
    }
    if !(a.noise.is_finite() && a.noise >= 0.0) {
        return crate::usage(&format!("--noise {} must be a number >= 0", a.noise));
    }
    let mut o = Options::new(a.sensor);
    if !a.start.is_empty() {
        if a.start.len() != usize::from(a.joints) || a.start.iter().any(|v| !v.is_finite()) {
            return crate::usage(&format!(
                "--start needs {} finite values in degrees (one per joint), got {:?}",
                a.joints, a.start
            ));
        }
        o.q0_deg[..a.start.len()].copy_from_slice(&a.start);
    }
    o.bind = a.bind;
    o.foreign_bind = a.foreign_bind;
    o.joints = usize::from(a.joints);
    o.faults = faults;
    o.seed = a.seed;
    o.duration = a.duration;
    o.comm_timeout = a.comm_timeout;
    o.servo = ServoParams {
        delay_cycles: a.servo_delay,
        lag_s: a.servo_lag.as_secs_f64(),
        ..ServoParams::default()
    };
    o.noise_deg = a.noise;
    o.verbose = true;
    let robot = match SimRobot::bind(o) {
        Ok(r) => r,
        Err(SimError::Config(e)) => return crate::usage(&e.to_string()),
        Err(e) => return crate::fail(&e.to_string()),
    };
    let stop = robot.stopper();
    // Ctrl-C / SIGTERM: the runtime's flag, handed to the loop's stopper
    runtime::signals::install();
    std::thread::spawn(move || {
        while !runtime::signals::stop_requested() {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        stop.store(true, Ordering::Relaxed);
    });
    let addr = robot
        .local_addr()
        .map_or_else(|e| e.to_string(), |a| a.to_string());
    let foreign = robot
        .foreign_addr()
        .map_or_else(|e| e.to_string(), |a| a.to_string());
    eprintln!(
        "egm-robot: sending EgmRobot every 4 ms from {addr} to {} ({} joints; foreign copies from {foreign})",
        a.sensor, a.joints
    );
    match robot.run() {
        Ok(report) => {
            println!("{report}");
            ExitCode::SUCCESS
        }
        Err(e) => crate::fail(&e.to_string()),
    }
}
