//! The check of every marker sample before it reaches the tip filter: what a camera (or a
//! corrupted sample in shared memory) can send that must not move the estimate.
//!
//! [`MarkerGuard::check`] refuses, in this order:
//!
//! | fault | rule |
//! |---|---|
//! | [`MarkerFault::NonFinite`] | a NaN or an infinity in the position, or in the velocity if flagged |
//! | [`MarkerFault::OutsideWorkspace`] | the position farther than [`MarkerGuard::max_reach_m`] from the base |
//! | [`MarkerFault::FromTheFuture`] | captured more than [`FUTURE_TOLERANCE_NS`] after it was received |
//! | [`MarkerFault::TooOld`] | captured more than `max_age` before it was received |
//! | [`MarkerFault::NotNewer`] | captured at or before the last accepted frame (a repeated or reordered frame) |
//! | [`MarkerFault::Frozen`] | the same position, bit for bit, as the previous [`MarkerGuard::frozen_after`] frames (a frozen camera: real noise never repeats a value) |
//!
//! A frame sequence number that goes back while the capture time goes forward is a restarted
//! camera: accepted, counted ([`MarkerGuard::camera_restarts`]). Samples without a marker
//! (`FLAG_VALID` clear) are not checked: they carry no measurement. The guard keeps no
//! estimate; the estimator's watchdog is fed only by frames the guard accepts, so a frozen or
//! broken camera ends in the same stale state as a silent one.

use crate::msg::MarkerSample;

/// How far in the future of its arrival a capture stamp may be, ns (clock granularity).
pub const FUTURE_TOLERANCE_NS: u64 = 1_000_000;

/// Why a marker sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MarkerFault {
    /// NaN or infinity in the position or the flagged velocity.
    NonFinite,
    /// Position outside the arm's reachable sphere.
    OutsideWorkspace,
    /// Capture stamp later than its arrival.
    FromTheFuture,
    /// Capture stamp too long before its arrival.
    TooOld,
    /// Captured at or before the last accepted frame.
    NotNewer,
    /// The same position as the previous frames: a frozen camera.
    Frozen,
}

impl MarkerFault {
    /// Every fault, in the order of [`MarkerGuard::counts`].
    pub const ALL: [MarkerFault; 6] = [
        Self::NonFinite,
        Self::OutsideWorkspace,
        Self::FromTheFuture,
        Self::TooOld,
        Self::NotNewer,
        Self::Frozen,
    ];

    /// A short name for logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::NonFinite => "non-finite",
            Self::OutsideWorkspace => "outside the workspace",
            Self::FromTheFuture => "stamped in the future",
            Self::TooOld => "too old",
            Self::NotNewer => "not newer than the last frame",
            Self::Frozen => "frozen camera",
        }
    }
}

/// The radius of the workspace sphere around the mount, m: twice the arm's natural length
/// (`sections` of `section_length_m`), far beyond what a real arm's chambers stretch it to. The
/// guard refuses markers outside it, and the reachability check of scenarios and goals
/// (`scenario::ReachabilityCheck`) refuses targets outside it, even where the controller's
/// linear axial model would elongate the arm that far.
pub fn workspace_radius_m(sections: usize, section_length_m: f64) -> f64 {
    2.0 * sections as f64 * section_length_m
}

/// The marker check and its counters.
#[derive(Debug, Clone)]
pub struct MarkerGuard {
    /// Largest distance of a plausible tip from the base origin, m.
    pub max_reach_m: f64,
    /// Largest age of a frame at arrival, ns.
    pub max_age_ns: u64,
    /// Refuse a frame whose position equals (bit for bit) that of this many previous frames;
    /// `None` switches the check off (a noise-free simulated camera repeats values).
    pub frozen_after: Option<u32>,
    last_accepted: Option<(u64, u64)>,
    last_position: Option<[u64; 3]>,
    repeats: u32,
    counts: [u64; 6],
    restarts: u64,
}

impl MarkerGuard {
    /// A guard refusing positions farther than `max_reach_m` from the base and frames older
    /// than `max_age_s` on arrival; frozen-camera detection after `frozen_after` repeats.
    pub fn new(max_reach_m: f64, max_age_s: f64, frozen_after: Option<u32>) -> Self {
        Self {
            max_reach_m,
            max_age_ns: (max_age_s.max(0.0) * 1e9) as u64,
            frozen_after,
            last_accepted: None,
            last_position: None,
            repeats: 0,
            counts: [0; 6],
            restarts: 0,
        }
    }

    /// The guard for an arm whose sections have natural length `section_length_m` (`sections`
    /// of them): the reachable sphere of [`workspace_radius_m`].
    pub fn for_arm(
        sections: usize,
        section_length_m: f64,
        max_age_s: f64,
        frozen_after: Option<u32>,
    ) -> Self {
        Self::new(
            workspace_radius_m(sections, section_length_m),
            max_age_s,
            frozen_after,
        )
    }

    /// Checks marker `m` received at `received_ns` (same clock as its stamps). A valid marker
    /// that passes is remembered as the last accepted frame.
    pub fn check(&mut self, m: &MarkerSample, received_ns: u64) -> Result<(), MarkerFault> {
        let verdict = self.verdict(m, received_ns);
        if let Err(f) = verdict {
            self.counts[f as usize] += 1;
        }
        verdict
    }

    fn verdict(&mut self, m: &MarkerSample, received_ns: u64) -> Result<(), MarkerFault> {
        let p = m.position_m;
        let finite = p.iter().all(|x| x.is_finite())
            && (m.velocity().is_none() || m.velocity_m_s.iter().all(|x| x.is_finite()));
        if !finite {
            return Err(MarkerFault::NonFinite);
        }
        if (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() > self.max_reach_m {
            return Err(MarkerFault::OutsideWorkspace);
        }
        if m.t_capture_ns > received_ns.saturating_add(FUTURE_TOLERANCE_NS) {
            return Err(MarkerFault::FromTheFuture);
        }
        if received_ns.saturating_sub(m.t_capture_ns) > self.max_age_ns {
            return Err(MarkerFault::TooOld);
        }
        if let Some((seq, t)) = self.last_accepted {
            if m.t_capture_ns <= t {
                return Err(MarkerFault::NotNewer);
            }
            if m.frame_seq <= seq {
                self.restarts += 1;
            }
        }
        let bits = p.map(f64::to_bits);
        if self.last_position == Some(bits) {
            self.repeats += 1;
        } else {
            self.repeats = 0;
            self.last_position = Some(bits);
        }
        if let Some(n) = self.frozen_after
            && self.repeats >= n
        {
            return Err(MarkerFault::Frozen);
        }
        self.last_accepted = Some((m.frame_seq, m.t_capture_ns));
        Ok(())
    }

    /// Samples refused so far, per fault in the order of [`MarkerFault::ALL`].
    pub fn counts(&self) -> [u64; 6] {
        self.counts
    }

    /// Samples refused so far for `fault`.
    pub fn count(&self, fault: MarkerFault) -> u64 {
        self.counts[fault as usize]
    }

    /// Camera restarts seen (the frame sequence went back with a newer capture time).
    pub fn camera_restarts(&self) -> u64 {
        self.restarts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::{Estimator, TipFilterParams};
    use proptest::prelude::*;

    const MS: u64 = 1_000_000;

    /// `PROPTEST_CASES` if set, else `default`.
    fn cases(default: u32) -> u32 {
        std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    }

    fn guard() -> MarkerGuard {
        MarkerGuard::for_arm(2, 0.23, 0.1, Some(3))
    }

    fn frame(k: u64, p: [f64; 3]) -> MarkerSample {
        // Captured at k * 8 ms, received 8 ms later.
        MarkerSample::new(k, (k + 1) * 8 * MS, k, k * 8 * MS, p)
    }

    fn received(m: &MarkerSample) -> u64 {
        m.t_ns
    }

    #[test]
    fn good_frames_pass() {
        let mut g = guard();
        for k in 1..100 {
            let m = frame(k, [0.01 * k as f64 * 1e-3, 0.0, 0.5]);
            assert_eq!(g.check(&m, received(&m)), Ok(()));
        }
        assert_eq!(g.counts(), [0; 6]);
    }

    #[test]
    fn non_finite_positions_and_velocities_are_refused() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut g = guard();
            let m = frame(1, [0.0, bad, 0.5]);
            assert_eq!(g.check(&m, received(&m)), Err(MarkerFault::NonFinite));
            let mut m = frame(2, [0.0, 0.0, 0.5]);
            m.velocity_m_s = [bad, 0.0, 0.0];
            m.flags |= MarkerSample::FLAG_HAS_VELOCITY;
            assert_eq!(g.check(&m, received(&m)), Err(MarkerFault::NonFinite));
            // Without FLAG_HAS_VELOCITY the velocity is not read.
            m.flags = MarkerSample::FLAG_VALID;
            assert_eq!(g.check(&m, received(&m)), Ok(()));
            assert_eq!(g.count(MarkerFault::NonFinite), 2);
        }
    }

    #[test]
    fn positions_outside_the_reachable_sphere_are_refused() {
        let mut g = guard();
        let m = frame(1, [0.0, 0.0, 0.93]);
        assert_eq!(
            g.check(&m, received(&m)),
            Err(MarkerFault::OutsideWorkspace)
        );
        let m = frame(1, [0.7, -0.7, 0.3]);
        assert_eq!(
            g.check(&m, received(&m)),
            Err(MarkerFault::OutsideWorkspace)
        );
        let m = frame(1, [0.0, 0.0, 0.91]);
        assert_eq!(g.check(&m, received(&m)), Ok(()));
    }

    #[test]
    fn stamps_from_the_future_or_far_past_are_refused() {
        let mut g = guard();
        let mut m = frame(100, [0.0, 0.0, 0.5]);
        m.t_capture_ns = m.t_ns + 2 * MS;
        assert_eq!(g.check(&m, received(&m)), Err(MarkerFault::FromTheFuture));
        m.t_capture_ns = u64::MAX;
        assert_eq!(g.check(&m, received(&m)), Err(MarkerFault::FromTheFuture));
        m.t_capture_ns = m.t_ns - 101 * MS;
        assert_eq!(g.check(&m, received(&m)), Err(MarkerFault::TooOld));
        m.t_capture_ns = 0;
        assert_eq!(g.check(&m, received(&m)), Err(MarkerFault::TooOld));
        // Within the clock tolerance: accepted.
        m.t_capture_ns = m.t_ns + MS / 2;
        assert_eq!(g.check(&m, received(&m)), Ok(()));
    }

    #[test]
    fn repeated_or_reordered_frames_are_refused_and_a_camera_restart_is_accepted() {
        let mut g = guard();
        let a = frame(5, [0.0, 0.0, 0.5]);
        assert_eq!(g.check(&a, received(&a)), Ok(()));
        // The same frame again.
        assert_eq!(g.check(&a, received(&a)), Err(MarkerFault::NotNewer));
        // An older frame, with a higher or lower sequence number.
        let mut b = frame(4, [0.0, 0.001, 0.5]);
        assert_eq!(g.check(&b, received(&a)), Err(MarkerFault::NotNewer));
        b.frame_seq = 6;
        assert_eq!(g.check(&b, received(&a)), Err(MarkerFault::NotNewer));
        // Sequence number back to 0 but a newer capture: the camera restarted.
        let mut c = frame(6, [0.0, 0.002, 0.5]);
        c.frame_seq = 0;
        assert_eq!(g.check(&c, received(&c)), Ok(()));
        assert_eq!(g.camera_restarts(), 1);
        assert_eq!(g.count(MarkerFault::NotNewer), 3);
    }

    #[test]
    fn a_frozen_camera_is_refused_after_three_repeats() {
        let mut g = guard();
        let p = [0.01, 0.02, 0.5];
        let results: Vec<_> = (1..8)
            .map(|k| {
                let m = frame(k, p);
                g.check(&m, received(&m))
            })
            .collect();
        // Frame 1 is new, 2..3 repeat it once and twice, 4 on repeat three times: frozen.
        assert_eq!(&results[..3], &[Ok(()), Ok(()), Ok(())]);
        assert!(results[3..].iter().all(|r| *r == Err(MarkerFault::Frozen)));
        // A new value is accepted again.
        let m = frame(9, [0.01, 0.02, 0.501]);
        assert_eq!(g.check(&m, received(&m)), Ok(()));
        // Switched off: repeats pass.
        let mut g = MarkerGuard::for_arm(2, 0.23, 0.1, None);
        for k in 1..10 {
            let m = frame(k, p);
            assert_eq!(g.check(&m, received(&m)), Ok(()));
        }
    }

    fn any_marker() -> impl Strategy<Value = MarkerSample> {
        (
            any::<[u64; 4]>(),
            any::<[u64; 3]>(),
            any::<[u64; 3]>(),
            any::<u32>(),
        )
            .prop_map(|(h, p, v, flags)| MarkerSample {
                seq: h[0],
                t_ns: h[1],
                frame_seq: h[2],
                t_capture_ns: h[3],
                // Random bit patterns: NaN, infinities, subnormals, huge values.
                position_m: p.map(f64::from_bits),
                velocity_m_s: v.map(f64::from_bits),
                flags,
                _pad: [0; 4],
            })
    }

    /// Mixes random bit patterns with plausible frames near the tip (so that the filter also
    /// sees sequences it accepts).
    fn marker_stream() -> impl Strategy<Value = Vec<MarkerSample>> {
        let plausible = (
            0u64..4_000,
            -0.1f64..0.1,
            -0.1f64..0.1,
            0.3f64..0.6,
            any::<u32>(),
        )
            .prop_map(|(k, x, y, z, flags)| {
                let mut m = frame(k, [x, y, z]);
                m.flags = flags | MarkerSample::FLAG_VALID;
                m
            });
        proptest::collection::vec(prop_oneof![any_marker(), plausible], 1..40)
    }

    proptest! {
        // 10^5 streams (about 2 10^6 markers) in CI; PROPTEST_CASES=1000000 for the longer run
        // (the README's Safety section).
        #![proptest_config(ProptestConfig::with_cases(cases(100_000)))]
        /// Random bit patterns through the guard and the estimator never panic, and the
        /// estimate the estimator publishes is always finite.
        #[test]
        fn random_markers_never_reach_the_estimate_unchecked(stream in marker_stream()) {
            let mut g = guard();
            let mut est = Estimator::new(TipFilterParams::default());
            for m in &stream {
                let now = m.t_ns;
                if m.is_valid() && g.check(m, now).is_ok() {
                    est.on_frame(now as f64 * 1e-9, m.t_capture_ns as f64 * 1e-9, m.position(), m.velocity());
                }
                if let Some(tip) = est.latest() {
                    prop_assert!(tip.position_m.iter().all(|x| x.is_finite()), "{tip:?}");
                    prop_assert!(tip.velocity_m_s.iter().all(|x| x.is_finite()), "{tip:?}");
                }
            }
        }
    }
}
