//! Delay margin of the PD loop around a double integrator.
//!
//! The plant is P(s) = 1/s² (the robot's inner loop follows ÿ_r) and the
//! feedback C(s) = k_p + k_v s; the feedforward ÿ_c does not enter the loop
//! and so does not affect stability. The loop gain L(jω) = (k_p + jωk_v)/(−ω²)
//! crosses |L| = 1 at ω_c² = (k_v² + √(k_v⁴ + 4k_p²))/2, the phase margin is
//! φ_m = π + arg L(jω_c) = atan(k_v ω_c / k_p), and the delay margin is the
//! extra loop delay that uses it up: L_m = φ_m/ω_c.
//! (25, 10): ω_c = 10.29 rad/s, φ_m = 76.3°, L_m = 129.5 ms;
//! (1000, 125): ω_c = 125.3 rad/s, φ_m = 86.3°, L_m = 12.03 ms.

/// Crossover, phase margin and delay margin of a loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Margins {
    /// Gain crossover frequency ω_c, rad/s.
    pub crossover_rad_s: f64,
    /// Phase margin φ_m, rad.
    pub phase_margin_rad: f64,
    /// Delay margin φ_m/ω_c, s.
    pub delay_margin_s: f64,
}

/// Gains that give no well-defined crossover.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MarginError {
    /// Gains or cut-off not finite, negative, or both gains zero.
    #[error("invalid gains kp={kp}, kv={kv} (finite, >= 0, not both 0)")]
    Gains {
        /// Position gain.
        kp: f64,
        /// Velocity gain.
        kv: f64,
    },
    /// Filter cut-off not finite and > 0.
    #[error("invalid filter cut-off {0} Hz")]
    Cutoff(f64),
}

fn check(kp: f64, kv: f64) -> Result<(), MarginError> {
    if !(kp.is_finite() && kv.is_finite() && kp >= 0.0 && kv >= 0.0 && kp + kv > 0.0) {
        return Err(MarginError::Gains { kp, kv });
    }
    Ok(())
}

/// Margins of 1/s² with PD feedback k_p + k_v s (closed form).
pub fn pd_double_integrator(kp: f64, kv: f64) -> Result<Margins, MarginError> {
    check(kp, kv)?;
    let wc = ((kv * kv + (kv.powi(4) + 4.0 * kp * kp).sqrt()) / 2.0).sqrt();
    let pm = (kv * wc).atan2(kp);
    Ok(Margins {
        crossover_rad_s: wc,
        phase_margin_rad: pm,
        delay_margin_s: pm / wc,
    })
}

/// Margins when the velocity feedback passes a first-order low-pass filter
/// 1/(1 + sT), T = 1/(2π·`filter_hz`) (as [`crate::control`] does with the
/// measured ẏ_a): C(s) = k_p + k_v s/(1 + sT). Solved numerically (bisection
/// on |L| = 1, which is monotone in ω); `None` gives the closed form.
pub fn pd_double_integrator_filtered(
    kp: f64,
    kv: f64,
    filter_hz: Option<f64>,
) -> Result<Margins, MarginError> {
    let Some(fc) = filter_hz else {
        return pd_double_integrator(kp, kv);
    };
    check(kp, kv)?;
    if !(fc.is_finite() && fc > 0.0) {
        return Err(MarginError::Cutoff(fc));
    }
    let t = 1.0 / (std::f64::consts::TAU * fc);
    let num = |w: f64| {
        let d = 1.0 + w * w * t * t;
        (kp + kv * w * w * t / d, kv * w / d)
    };
    let mag = |w: f64| {
        let (re, im) = num(w);
        re.hypot(im) / (w * w)
    };
    let (mut lo, mut hi) = (1e-9f64, 1e9f64);
    for _ in 0..200 {
        let mid = (lo * hi).sqrt();
        if mag(mid) > 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let wc = (lo * hi).sqrt();
    let (re, im) = num(wc);
    let pm = im.atan2(re);
    Ok(Margins {
        crossover_rad_s: wc,
        phase_margin_rad: pm,
        delay_margin_s: pm / wc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_delay_margins() {
        let a = pd_double_integrator(25.0, 10.0).unwrap();
        let b = pd_double_integrator(1000.0, 125.0).unwrap();
        println!("2DOF {a:?}\nbaseline {b:?}");
        assert!((a.delay_margin_s - 0.130).abs() <= 0.005, "{a:?}");
        assert!((b.delay_margin_s - 0.012).abs() <= 0.001, "{b:?}");
        assert!((a.crossover_rad_s - 10.29).abs() < 0.01);
        assert!((b.crossover_rad_s - 125.25).abs() < 0.01);
        // The numeric solver agrees with the closed form for a fast filter.
        let n = pd_double_integrator_filtered(25.0, 10.0, Some(1e7)).unwrap();
        assert!((n.delay_margin_s - a.delay_margin_s).abs() < 1e-6);
        // The default 20 Hz velocity filter costs the 2DOF loop < 15 ms.
        let f = pd_double_integrator_filtered(25.0, 10.0, Some(20.0)).unwrap();
        println!("2DOF with 20 Hz filter {f:?}");
        assert!(f.delay_margin_s > 0.115 && f.delay_margin_s < a.delay_margin_s);
        assert!(pd_double_integrator(0.0, 0.0).is_err());
        assert!(pd_double_integrator(f64::NAN, 1.0).is_err());
    }
}
