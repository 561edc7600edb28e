//! Scenario files: everything the digital twin simulates, one TOML file per scenario, every
//! parameter with its unit in the key name.
//!
//! Loading is three steps, so that errors can always name the file, the key and what was
//! expected: parse the TOML into a value tree, apply `--set KEY=VALUE` overrides to that tree by
//! dotted path, then deserialise (unknown keys are refused) and validate ranges.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read the scenario: {source}")]
    Io {
        /// The scenario file.
        file: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{file}: not valid TOML: {message}")]
    Syntax {
        /// The scenario file.
        file: String,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A key has the wrong type, is unknown, is missing, or is out of range.
    #[error("{file}: key `{key}`: {expected}")]
    Invalid {
        /// The scenario file.
        file: String,
        /// Dotted path of the offending key.
        key: String,
        /// What was expected there (and what was found, when known).
        expected: String,
    },
    /// A `--set KEY=VALUE` override could not be applied.
    #[error("{file}: override `{arg}`: {reason}")]
    Override {
        /// The scenario file.
        file: String,
        /// The override as given.
        arg: String,
        /// Why it was refused.
        reason: String,
    },
}

/// One LED of the beacon (docs/model.md §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LedCfg {
    /// Radiant gain `gamma_i` of eq. 1, V·m².
    pub gamma_v_m2: f64,
    /// Angular spread `sigma_i` of eq. 1, rad.
    pub sigma_rad: f64,
    /// Tilt `beta_i` of the LED axis from nadir, rad.
    pub tilt_rad: f64,
    /// Azimuth `alpha_i` of the tilt, rad (0 = toward +x, pi = toward -x).
    pub azimuth_rad: f64,
    /// Flicker frequency, Hz (documentation only: demodulation is not simulated at carrier level).
    #[serde(default)]
    pub frequency_hz: f64,
    /// Extra position offset added to the separation layout, world frame, m.
    #[serde(default)]
    pub offset_m: [f64; 3],
    /// Radiant intensity versus the angle from the axis, relative to the axis (the twin's
    /// optics; absent = eq. 1's Gaussian of width `sigma_rad`). With a table, `sigma_rad` is only
    /// the nominal width handed to the estimators' initial model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pattern: Option<AngularTableCfg>,
    /// Manufacturing spread of this LED, relative standard deviation: each beacon unit (seeded
    /// by `beacon.unit_seed`) gets a gain factor `1 + spread·N(0,1)` and an angular stretch of
    /// the pattern `1 + spread·N(0,1)`.
    #[serde(default)]
    pub pattern_spread: f64,
}

/// A relative value versus angle (a datasheet polar plot): interpolated (monotone cubic), 1.0 on
/// the axis, 0 beyond the last angle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AngularTableCfg {
    /// Angles from the axis, degrees, strictly increasing from 0.
    pub angle_deg: Vec<f64>,
    /// Relative values (>= 0, 1.0 at 0 deg).
    pub relative: Vec<f64>,
}

/// The room: a box with Lambertian surfaces (diffuse reflections of the beacon's light).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomCfg {
    /// Room size (x, y, z), m.
    pub size_m: [f64; 3],
    /// Position of the beacon centre in the room, from the floor corner at minimum x and y, m.
    pub beacon_position_m: [f64; 3],
    /// Diffuse reflectance of the floor at the LEDs' wavelength (0..=1).
    pub albedo_floor: f64,
    /// Diffuse reflectance of the walls (0..=1).
    pub albedo_walls: f64,
    /// Diffuse reflectance of the ceiling (0..=1).
    pub albedo_ceiling: f64,
    /// Largest patch edge of the surfaces' discretisation, m.
    #[serde(default = "default_patch_m")]
    pub patch_m: f64,
    /// Number of bounces simulated (1 = walls and floor lit by the LEDs only; 2 adds what they
    /// light in turn: floor → ceiling, floor → walls).
    #[serde(default = "default_bounces")]
    pub bounces: u32,
    /// Node spacing of the tabulated indirect light the twin interpolates, m (the indirect
    /// light varies over metres; 0 = gather over every patch at every sample).
    #[serde(default = "default_gather_grid_m")]
    pub gather_grid_m: f64,
}

/// Ambient light at the receiver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmbientCfg {
    /// DC irradiance on the photodiodes within their spectral band, W/m².
    pub irradiance_w_m2: f64,
    /// Frequencies of modulated lighting (lamp drivers, ballasts), Hz.
    #[serde(default)]
    pub interference_hz: Vec<f64>,
    /// Their modulation depths (fraction of the DC irradiance), one per frequency.
    #[serde(default)]
    pub interference_depth: Vec<f64>,
    /// Mains flicker frequency, Hz (twice the mains frequency: 100 or 120).
    #[serde(default = "default_mains_hz")]
    pub mains_hz: f64,
    /// Mains flicker depth (fraction of the DC irradiance).
    #[serde(default)]
    pub mains_depth: f64,
}

/// The receiver's analogue front end (photodiode to demodulated amplitude), needed with ambient
/// light.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrontEndCfg {
    /// Radiant sensitive area of one photodiode, mm².
    pub photodiode_area_mm2: f64,
    /// Responsivity at the LEDs' wavelength, A/W.
    pub responsivity_a_w: f64,
    /// Photocurrent amplitude at the carrier to demodulated amplitude, V/A.
    pub volts_per_amp: f64,
    /// Quality factor of the band-pass around each carrier.
    pub bandpass_q: f64,
    /// Corner of the demodulator's low-pass, Hz.
    pub demod_bandwidth_hz: f64,
}

/// The ceiling beacon, centred at the world origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeaconCfg {
    /// The LEDs (2 or 3), LED1 first.
    pub leds: Vec<LedCfg>,
    /// Spacing between consecutive LEDs along world x, m; the row is centred on the origin
    /// (LED i, counted from 0, at x = ((n-1)/2 - i) · separation: LED1 at +x, as in
    /// `inlock_core::model::Beacon::paper_default`). 0 = co-located (the estimators' assumption).
    pub led_separation_m: f64,
    /// Seed of this beacon unit's manufacturing spread (see `beacon.leds.N.pattern_spread`).
    #[serde(default)]
    pub unit_seed: u64,
    /// The beacon's clock against the receiver's (`samples::beacon_clock::BeaconClock`): slot
    /// phase at time 0, s (0 <= phase < one beacon frame).
    #[serde(default)]
    pub slot_phase_s: f64,
    /// Beacon clock rate minus the receiver's, ppm (signed).
    #[serde(default)]
    pub clock_error_ppm: f64,
    /// Slow drift of that clock error, ppm/s.
    #[serde(default)]
    pub clock_drift_ppm_per_s: f64,
    /// Whether the time-multiplexed frame ends in a dark slot (every LED off for one slot), as
    /// the firmware beacon's does (`inlock_fw_logic::beacon::SlotSequence`). Absent: each twin's
    /// own frame — the slot-level twin the paper's (one slot per LED, no dark slot), the
    /// sample-level twin the firmware's (its lock needs the dark slot, so `false` is refused
    /// there). See [`Scenario::dark_slot`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dark_slot: Option<bool>,
}

impl BeaconCfg {
    /// The beacon's clock of these keys.
    pub fn clock(&self) -> crate::samples::beacon_clock::BeaconClock {
        crate::samples::beacon_clock::BeaconClock {
            slot_phase_s: self.slot_phase_s,
            clock_error_ppm: self.clock_error_ppm,
            clock_drift_ppm_per_s: self.clock_drift_ppm_per_s,
        }
    }

    /// The firmware beacon's slot sequence for these LEDs (time multiplexing adds a dark slot).
    pub fn sequence(&self, multiplexing: bool) -> inlock_fw_logic::beacon::SlotSequence {
        use inlock_fw_logic::beacon::{Multiplexing, SlotSequence};
        let m = if multiplexing {
            Multiplexing::Time
        } else {
            Multiplexing::Frequency
        };
        SlotSequence::new(self.leds.len() as u8, m)
    }
}

/// The receiver board on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReceiverCfg {
    /// Photodiode positions A, B, C in the body frame, m (A is the body origin).
    pub pd_positions_m: [[f64; 3]; 3],
    /// Nominal distance of the receiver plane below the beacon on a level floor, m.
    pub height_m: f64,
    /// Position of the body origin (PD A) relative to the robot's wheel-axle centre, robot
    /// frame (forward, left), m.
    #[serde(default)]
    pub mount_offset_m: [f64; 2],
    /// Photodiode response versus the angle of incidence, relative to normal incidence
    /// (absent = eq. 1's cosine).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub photodiode_response: Option<AngularTableCfg>,
    /// Unit-to-unit spread of each photodiode, relative standard deviation: responsivity factor
    /// `1 + spread·N(0,1)` and angular stretch of the response `1 + spread·N(0,1)`.
    #[serde(default)]
    pub photodiode_response_spread: f64,
    /// Mounting tilt error of each photodiode's normal, standard deviation per axis, rad.
    #[serde(default)]
    pub photodiode_tilt_std_rad: f64,
    /// Seed of this receiver unit's spreads and tilts.
    #[serde(default)]
    pub unit_seed: u64,
    /// The analogue front end (needed with `[ambient]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub front_end: Option<FrontEndCfg>,
    /// Which receiver makes the optical frames: `off` (default) draws one amplitude per slot;
    /// the others run the twin at the ADC's sample level (`crate::samples`) and the firmware's
    /// slot logic on it: `locked` (the device: free-running until the slot lock holds),
    /// `synchronised` (the true beacon phase handed to the receiver) or `free_running` (the
    /// largest-2-ms-mean envelope, fixed LED times).
    #[serde(default)]
    pub sample_level: crate::samples::SampleLevel,
    /// Keep the ADC samples of a sample-level run (`inlock-sim run` writes them to the
    /// recording's `/inlock/adc_samples` channel, so that the lock can be replayed).
    #[serde(default)]
    pub record_samples: bool,
}

/// TurtleBot3 Burger kinematics (differential drive) and its path follower.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotCfg {
    /// Maximum forward speed, m/s (Burger spec: 0.22).
    pub max_speed_m_s: f64,
    /// Maximum yaw rate, rad/s (Burger spec: 2.84).
    pub max_yaw_rate_rad_s: f64,
    /// Linear acceleration limit, m/s².
    pub max_accel_m_s2: f64,
    /// Yaw acceleration limit, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// Commanded cruise speed along the path, m/s (paper: about 0.2).
    pub cruise_speed_m_s: f64,
    /// Pure-pursuit look-ahead distance, m.
    pub lookahead_m: f64,
    /// Integration step of the kinematics, s.
    pub step_s: f64,
}

/// The path the robot follows. All shapes are centred on `center_m` (world x, y, m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TrajectoryCfg {
    /// Back and forth along a straight segment, turning in place at the ends.
    Line {
        /// Centre, m.
        center_m: [f64; 2],
        /// Segment length, m.
        length_m: f64,
        /// Direction of the segment, rad from world +x.
        direction_rad: f64,
    },
    /// A circle, counter-clockwise.
    Circle {
        /// Centre, m.
        center_m: [f64; 2],
        /// Radius, m.
        radius_m: f64,
    },
    /// A figure-eight (lemniscate of Gerono): x = a sin t, y = b sin t cos t.
    FigureEight {
        /// Centre, m.
        center_m: [f64; 2],
        /// Full extent along x, m.
        length_m: f64,
        /// Full extent along y, m.
        width_m: f64,
    },
    /// Boustrophedon coverage of a rectangle: rows along x, spaced along y.
    Lawnmower {
        /// Centre, m.
        center_m: [f64; 2],
        /// Rectangle size (x, y), m.
        size_m: [f64; 2],
        /// Row spacing, m.
        spacing_m: f64,
    },
    /// Random waypoints, uniform in a rectangle (drawn from the run's seed).
    RandomWaypoints {
        /// Centre, m.
        center_m: [f64; 2],
        /// Rectangle size (x, y), m.
        size_m: [f64; 2],
        /// Number of waypoints before the path repeats.
        count: usize,
    },
    /// The calibration sweep: a lawnmower along x then one along y over the same rectangle, so
    /// the calibration sees the area at several headings.
    CalibrationSweep {
        /// Centre, m.
        center_m: [f64; 2],
        /// Rectangle size (x, y), m.
        size_m: [f64; 2],
        /// Row spacing, m.
        spacing_m: f64,
        /// Static dwells per lap of the sweep: the robot stops this many times, evenly spaced
        /// along the path, so the calibration can measure the noise at rest.
        #[serde(default)]
        dwells: usize,
        /// Length of each dwell once the robot has stopped, s.
        #[serde(default)]
        dwell_s: f64,
    },
}

/// Floor unevenness (gives small roll, pitch and height changes) and an optional ramp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorCfg {
    /// Standard deviation of the floor slope (roll and pitch of the robot), rad.
    pub tilt_std_rad: f64,
    /// Typical wavelength of the unevenness, m.
    pub wavelength_m: f64,
    /// Number of random plane-wave components of the height field.
    pub components: usize,
    /// Constant floor gradient (dh/dx, dh/dy), m/m: a ramp that raises the receiver.
    #[serde(default)]
    pub ramp_gradient: [f64; 2],
}

/// Occlusion events: one photodiode shadowed for a while.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OcclusionCfg {
    /// Mean onset rate (Poisson), events per second.
    pub rate_per_s: f64,
    /// Duration of one event, s.
    pub duration_s: f64,
    /// Amplitude factor of the shadowed photodiode during the event (0 = fully dark).
    pub attenuation: f64,
}

/// The optical chain after eq. 1: demodulator, ADC, timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpticsCfg {
    /// LED time multiplexing: each LED emits alone for `slot_ms`, so the LEDs are sampled at
    /// different poses; off = frequency division, all LEDs sampled at the frame time.
    pub multiplexing: bool,
    /// Slot length with multiplexing, ms (paper: 15).
    pub slot_ms: f64,
    /// Optical frame rate without multiplexing, Hz.
    pub frame_rate_hz: f64,
    /// Additive demodulator noise, standard deviation, V.
    pub additive_noise_v: f64,
    /// Proportional (multiplicative) noise, standard deviation as a fraction of the amplitude.
    pub proportional_noise: f64,
    /// Ambient offset added to every demodulated amplitude, V.
    pub ambient_offset_v: f64,
    /// Per-photodiode spread of that offset (drawn once per run), V.
    pub ambient_offset_std_v: f64,
    /// Common-mode gain drift of the beacon (both LEDs together: supply, temperature), as a
    /// stationary standard deviation of the relative gain (Ornstein–Uhlenbeck process). It
    /// cancels in `ln(V2/V1)` but not in `V1` alone.
    #[serde(default)]
    pub gain_drift_std: f64,
    /// Correlation time of that drift, s.
    #[serde(default = "one")]
    pub gain_drift_tau_s: f64,
    /// ADC resolution, bits (0 = ideal, no quantisation).
    pub adc_bits: u32,
    /// ADC full scale, V (values clip to 0 ..= full scale).
    pub adc_full_scale_v: f64,
    /// Occlusion events.
    pub occlusion: OcclusionCfg,
}

/// The Bosch BNO055 in its raw (non-fusion) mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuCfg {
    /// Output data rate, Hz.
    pub rate_hz: f64,
    /// Gyroscope white-noise density, rad/s/√Hz.
    pub gyro_noise_density_rad_s_sqrt_hz: f64,
    /// Gyroscope bandwidth used with the density, Hz.
    pub gyro_bandwidth_hz: f64,
    /// Per-axis gyroscope zero-rate offset, standard deviation (drawn per run), rad/s.
    pub gyro_bias_std_rad_s: f64,
    /// Gyroscope bias random walk, rad/s per √s.
    pub gyro_bias_walk_rad_s_sqrt_s: f64,
    /// Gyroscope scale error, standard deviation (fraction).
    pub gyro_scale_std: f64,
    /// Gyroscope range, rad/s (saturates).
    pub gyro_range_rad_s: f64,
    /// Accelerometer white-noise density, m/s²/√Hz.
    pub accel_noise_density_m_s2_sqrt_hz: f64,
    /// Accelerometer bandwidth used with the density, Hz.
    pub accel_bandwidth_hz: f64,
    /// Per-axis accelerometer zero-g offset, standard deviation (drawn per run), m/s².
    pub accel_bias_std_m_s2: f64,
    /// Accelerometer bias random walk, m/s² per √s.
    pub accel_bias_walk_m_s2_sqrt_s: f64,
    /// Accelerometer scale error, standard deviation (fraction).
    pub accel_scale_std: f64,
    /// Accelerometer range, m/s² (saturates).
    pub accel_range_m_s2: f64,
    /// Vibration of the chassis while driving: white specific-force noise per m/s of speed,
    /// m/s² per (m/s).
    #[serde(default)]
    pub vibration_m_s2_per_m_s: f64,
}

/// The reference system (motion capture).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MocapCfg {
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// Position noise per axis, standard deviation, m.
    pub position_noise_m: f64,
    /// Orientation noise per axis (small rotation), standard deviation, rad.
    pub orientation_noise_rad: f64,
}

/// The estimator the simulated firmware runs (its Estimate frames go into the recording).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorCfg {
    /// Run the estimator and emit Estimate frames.
    pub enabled: bool,
    /// Estimator configuration TOML, relative to the scenario file (empty = paper defaults).
    #[serde(default)]
    pub config: String,
    /// Calibration TOML, relative to the scenario file (empty = no estimator output).
    #[serde(default)]
    pub calibration: String,
}

/// The serial link and device housekeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkCfg {
    /// Baud rate used to time the frames' arrival, bit/s (10 bits per byte).
    pub baud: u32,
    /// Fixed host-side latency added to every frame, µs.
    pub latency_us: u64,
    /// Period of the Status frames, s.
    pub status_period_s: f64,
    /// Host clock at device time 0, ns since the Unix epoch (fixed so runs are reproducible).
    pub host_epoch_ns: u64,
}

/// A complete scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name.
    pub name: String,
    /// What the scenario is for.
    #[serde(default)]
    pub description: String,
    /// Default seed of the random streams.
    pub seed: u64,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// The beacon.
    pub beacon: BeaconCfg,
    /// The receiver.
    pub receiver: ReceiverCfg,
    /// The robot.
    pub robot: RobotCfg,
    /// The path.
    pub trajectory: TrajectoryCfg,
    /// The floor.
    pub floor: FloorCfg,
    /// The optical chain.
    pub optics: OpticsCfg,
    /// The room (diffuse reflections); absent = a black room, direct light only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub room: Option<RoomCfg>,
    /// Ambient light; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ambient: Option<AmbientCfg>,
    /// The IMU.
    pub imu: ImuCfg,
    /// The reference system.
    pub mocap: MocapCfg,
    /// The simulated firmware's estimator.
    pub estimator: EstimatorCfg,
    /// The link.
    pub link: LinkCfg,
    /// Directory of the scenario file (paths inside are relative to it); not part of the file.
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The scenario TOML after overrides, as stored in recordings; not part of the file.
    #[serde(skip)]
    pub source_toml: String,
}

impl Scenario {
    /// Loads `path`, applies the `KEY=VALUE` overrides in order, and validates.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Scenario, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: file.clone(),
            source,
        })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::from_toml_str(&text, &file, &base, overrides)
    }

    /// Parses scenario text (`file` names it in errors; `base_dir` resolves relative paths).
    pub fn from_toml_str(
        text: &str,
        file: &str,
        base_dir: &Path,
        overrides: &[String],
    ) -> Result<Scenario, ScenarioError> {
        let mut table = parse_with_base(text, file, base_dir, 0)?;
        for arg in overrides {
            apply_override(&mut table, arg).map_err(|reason| ScenarioError::Override {
                file: file.to_string(),
                arg: arg.clone(),
                reason,
            })?;
        }
        let value = toml::Value::Table(table.clone());
        let mut scenario: Scenario =
            serde_path_to_error::deserialize(value).map_err(|e| ScenarioError::Invalid {
                file: file.to_string(),
                key: path_string(e.path()),
                expected: clean_message(&e.inner().to_string()),
            })?;
        scenario.base_dir = base_dir.to_path_buf();
        scenario.source_toml = toml::to_string(&table).unwrap_or_else(|_| text.to_string());
        scenario.validate(file)?;
        Ok(scenario)
    }

    /// Range checks that the types cannot express.
    fn validate(&self, file: &str) -> Result<(), ScenarioError> {
        let bad = |key: &str, expected: &str| ScenarioError::Invalid {
            file: file.to_string(),
            key: key.to_string(),
            expected: format!("expected {expected}"),
        };
        let pos = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(key, &format!("a finite number > 0, found {v}")))
            }
        };
        let nonneg = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(key, &format!("a finite number >= 0, found {v}")))
            }
        };
        pos("duration_s", self.duration_s)?;
        if !(2..=inlock_core::MAX_LEDS).contains(&self.beacon.leds.len()) {
            return Err(bad(
                "beacon.leds",
                &format!("2 or 3 LED tables, found {}", self.beacon.leds.len()),
            ));
        }
        for (i, led) in self.beacon.leds.iter().enumerate() {
            pos(&format!("beacon.leds.{i}.gamma_v_m2"), led.gamma_v_m2)?;
            pos(&format!("beacon.leds.{i}.sigma_rad"), led.sigma_rad)?;
            if !(0.0..std::f64::consts::FRAC_PI_2).contains(&led.tilt_rad) {
                return Err(bad(
                    &format!("beacon.leds.{i}.tilt_rad"),
                    &format!("a tilt in [0, pi/2) rad, found {}", led.tilt_rad),
                ));
            }
        }
        for (i, led) in self.beacon.leds.iter().enumerate() {
            if let Some(t) = &led.pattern {
                crate::optics::table::check(&t.angle_deg, &t.relative)
                    .map_err(|e| bad(&format!("beacon.leds.{i}.pattern"), &e))?;
            }
            nonneg(
                &format!("beacon.leds.{i}.pattern_spread"),
                led.pattern_spread,
            )?;
            if led.pattern_spread > 0.3 {
                return Err(bad(
                    &format!("beacon.leds.{i}.pattern_spread"),
                    &format!("a relative spread <= 0.3, found {}", led.pattern_spread),
                ));
            }
        }
        nonneg("beacon.led_separation_m", self.beacon.led_separation_m)?;
        let rx = &self.receiver;
        if let Some(t) = &rx.photodiode_response {
            crate::optics::table::check(&t.angle_deg, &t.relative)
                .map_err(|e| bad("receiver.photodiode_response", &e))?;
        }
        nonneg(
            "receiver.photodiode_response_spread",
            rx.photodiode_response_spread,
        )?;
        if rx.photodiode_response_spread > 0.3 {
            return Err(bad(
                "receiver.photodiode_response_spread",
                &format!(
                    "a relative spread <= 0.3, found {}",
                    rx.photodiode_response_spread
                ),
            ));
        }
        nonneg(
            "receiver.photodiode_tilt_std_rad",
            rx.photodiode_tilt_std_rad,
        )?;
        if rx.photodiode_tilt_std_rad > 0.2 {
            return Err(bad(
                "receiver.photodiode_tilt_std_rad",
                &format!(
                    "a mounting error <= 0.2 rad, found {}",
                    rx.photodiode_tilt_std_rad
                ),
            ));
        }
        if let Some(fe) = &rx.front_end {
            pos(
                "receiver.front_end.photodiode_area_mm2",
                fe.photodiode_area_mm2,
            )?;
            pos("receiver.front_end.responsivity_a_w", fe.responsivity_a_w)?;
            pos("receiver.front_end.volts_per_amp", fe.volts_per_amp)?;
            pos("receiver.front_end.bandpass_q", fe.bandpass_q)?;
            pos(
                "receiver.front_end.demod_bandwidth_hz",
                fe.demod_bandwidth_hz,
            )?;
        }
        if let Some(r) = &self.room {
            for (k, v) in r.size_m.iter().enumerate() {
                pos(&format!("room.size_m.{k}"), *v)?;
            }
            for k in 0..3 {
                let b = r.beacon_position_m[k];
                if !(b.is_finite() && b > 0.0 && b <= r.size_m[k]) {
                    return Err(bad(
                        &format!("room.beacon_position_m.{k}"),
                        &format!("a position inside the room (0, {}], found {b}", r.size_m[k]),
                    ));
                }
            }
            if self.receiver.height_m.is_nan() || self.receiver.height_m >= r.beacon_position_m[2] {
                return Err(bad(
                    "receiver.height_m",
                    &format!(
                        "a receiver above the floor: height below the beacon < {} m (the \
                         beacon's height in the room), found {}",
                        r.beacon_position_m[2], self.receiver.height_m
                    ),
                ));
            }
            for (k, v) in [
                ("room.albedo_floor", r.albedo_floor),
                ("room.albedo_walls", r.albedo_walls),
                ("room.albedo_ceiling", r.albedo_ceiling),
            ] {
                if !(0.0..=1.0).contains(&v) {
                    return Err(bad(k, &format!("an albedo in [0, 1], found {v}")));
                }
            }
            pos("room.patch_m", r.patch_m)?;
            let patches: f64 = 2.0
                * ((r.size_m[0] / r.patch_m).ceil() * (r.size_m[1] / r.patch_m).ceil()
                    + (r.size_m[0] / r.patch_m).ceil() * (r.size_m[2] / r.patch_m).ceil()
                    + (r.size_m[1] / r.patch_m).ceil() * (r.size_m[2] / r.patch_m).ceil());
            if patches > 40_000.0 {
                return Err(bad(
                    "room.patch_m",
                    &format!("at most 40000 patches, found {patches} (raise patch_m)"),
                ));
            }
            nonneg("room.gather_grid_m", r.gather_grid_m)?;
            if !(1..=4).contains(&r.bounces) {
                return Err(bad("room.bounces", "1 to 4 bounces"));
            }
        }
        if let Some(a) = &self.ambient {
            nonneg("ambient.irradiance_w_m2", a.irradiance_w_m2)?;
            if a.interference_hz.len() != a.interference_depth.len() {
                return Err(bad(
                    "ambient.interference_depth",
                    &format!(
                        "one depth per frequency of `ambient.interference_hz`, found {} \
                         depths for {} frequencies",
                        a.interference_depth.len(),
                        a.interference_hz.len()
                    ),
                ));
            }
            for (k, f) in a.interference_hz.iter().enumerate() {
                pos(&format!("ambient.interference_hz.{k}"), *f)?;
            }
            for (k, m) in a.interference_depth.iter().enumerate() {
                if !(0.0..=1.0).contains(m) {
                    return Err(bad(
                        &format!("ambient.interference_depth.{k}"),
                        &format!("a modulation depth in [0, 1], found {m}"),
                    ));
                }
            }
            pos("ambient.mains_hz", a.mains_hz)?;
            if !(0.0..=1.0).contains(&a.mains_depth) {
                return Err(bad(
                    "ambient.mains_depth",
                    &format!("a modulation depth in [0, 1], found {}", a.mains_depth),
                ));
            }
            if rx.front_end.is_none() {
                return Err(bad(
                    "receiver.front_end",
                    "a [receiver.front_end] table (photodiode area, responsivity, gain, \
                     band-pass) to turn `[ambient]` light into volts",
                ));
            }
            for (i, led) in self.beacon.leds.iter().enumerate() {
                pos(&format!("beacon.leds.{i}.frequency_hz"), led.frequency_hz)?;
            }
        }
        let beacon_frame_s =
            f64::from(self.beacon.sequence(self.optics.multiplexing).frame_us()) * 1e-6;
        self.beacon
            .clock()
            .validate(beacon_frame_s)
            .map_err(|(key, expected)| ScenarioError::Invalid {
                file: file.to_string(),
                key: key.to_string(),
                expected,
            })?;
        if self.beacon.dark_slot == Some(true) && !self.optics.multiplexing {
            return Err(bad(
                "beacon.dark_slot",
                "absent or false with optics.multiplexing = false (frequency division has no \
                 slots)",
            ));
        }
        if self.beacon.dark_slot == Some(false)
            && self.optics.multiplexing
            && self.receiver.sample_level != crate::samples::SampleLevel::Off
        {
            return Err(bad(
                "beacon.dark_slot",
                "absent or true with receiver.sample_level other than off (the firmware beacon \
                 sends a dark slot and the slot lock finds the frame start by it)",
            ));
        }
        if self.receiver.record_samples
            && self.receiver.sample_level == crate::samples::SampleLevel::Off
        {
            return Err(bad(
                "receiver.record_samples",
                "false unless receiver.sample_level is locked, synchronised or free_running (the \
                 slot-level twin makes no samples)",
            ));
        }
        if self.receiver.sample_level != crate::samples::SampleLevel::Off && self.ambient.is_some()
        {
            return Err(bad(
                "receiver.sample_level",
                "off with [ambient] (the sample-level twin has no ambient-light tones)",
            ));
        }
        pos("receiver.height_m", self.receiver.height_m)?;
        if self.receiver.pd_positions_m.iter().any(|p| p[2] != 0.0) {
            return Err(bad(
                "receiver.pd_positions_m",
                "photodiodes in the body x-y plane (z = 0)",
            ));
        }
        pos("robot.max_speed_m_s", self.robot.max_speed_m_s)?;
        pos("robot.max_yaw_rate_rad_s", self.robot.max_yaw_rate_rad_s)?;
        pos("robot.max_accel_m_s2", self.robot.max_accel_m_s2)?;
        pos(
            "robot.max_yaw_accel_rad_s2",
            self.robot.max_yaw_accel_rad_s2,
        )?;
        pos("robot.cruise_speed_m_s", self.robot.cruise_speed_m_s)?;
        pos("robot.lookahead_m", self.robot.lookahead_m)?;
        if !(self.robot.step_s > 0.0 && self.robot.step_s <= 0.005) {
            return Err(bad("robot.step_s", "a step in (0, 0.005] s"));
        }
        match &self.trajectory {
            TrajectoryCfg::Line { length_m, .. } => pos("trajectory.length_m", *length_m)?,
            TrajectoryCfg::Circle { radius_m, .. } => pos("trajectory.radius_m", *radius_m)?,
            TrajectoryCfg::FigureEight {
                length_m, width_m, ..
            } => {
                pos("trajectory.length_m", *length_m)?;
                pos("trajectory.width_m", *width_m)?;
            }
            TrajectoryCfg::Lawnmower {
                size_m, spacing_m, ..
            } => {
                pos("trajectory.size_m.0", size_m[0])?;
                pos("trajectory.size_m.1", size_m[1])?;
                pos("trajectory.spacing_m", *spacing_m)?;
            }
            TrajectoryCfg::CalibrationSweep {
                size_m,
                spacing_m,
                dwells,
                dwell_s,
                ..
            } => {
                pos("trajectory.size_m.0", size_m[0])?;
                pos("trajectory.size_m.1", size_m[1])?;
                pos("trajectory.spacing_m", *spacing_m)?;
                nonneg("trajectory.dwell_s", *dwell_s)?;
                if *dwells > 0 && *dwell_s <= 0.0 {
                    return Err(bad(
                        "trajectory.dwell_s",
                        &format!("a dwell length > 0 s with {dwells} dwells, found {dwell_s}"),
                    ));
                }
                if *dwells > 1000 {
                    return Err(bad("trajectory.dwells", "at most 1000 dwells per lap"));
                }
            }
            TrajectoryCfg::RandomWaypoints { size_m, count, .. } => {
                pos("trajectory.size_m.0", size_m[0])?;
                pos("trajectory.size_m.1", size_m[1])?;
                if *count < 2 {
                    return Err(bad("trajectory.count", "at least 2 waypoints"));
                }
            }
        }
        nonneg("floor.tilt_std_rad", self.floor.tilt_std_rad)?;
        pos("floor.wavelength_m", self.floor.wavelength_m)?;
        pos("optics.slot_ms", self.optics.slot_ms)?;
        pos("optics.frame_rate_hz", self.optics.frame_rate_hz)?;
        nonneg("optics.additive_noise_v", self.optics.additive_noise_v)?;
        nonneg("optics.proportional_noise", self.optics.proportional_noise)?;
        nonneg(
            "optics.ambient_offset_std_v",
            self.optics.ambient_offset_std_v,
        )?;
        nonneg("optics.gain_drift_std", self.optics.gain_drift_std)?;
        pos("optics.gain_drift_tau_s", self.optics.gain_drift_tau_s)?;
        if self.optics.adc_bits > 24 {
            return Err(bad("optics.adc_bits", "0 (ideal) to 24 bits"));
        }
        pos("optics.adc_full_scale_v", self.optics.adc_full_scale_v)?;
        nonneg(
            "optics.occlusion.rate_per_s",
            self.optics.occlusion.rate_per_s,
        )?;
        nonneg(
            "optics.occlusion.duration_s",
            self.optics.occlusion.duration_s,
        )?;
        if !(0.0..=1.0).contains(&self.optics.occlusion.attenuation) {
            return Err(bad("optics.occlusion.attenuation", "a factor in [0, 1]"));
        }
        pos("imu.rate_hz", self.imu.rate_hz)?;
        for (k, v) in [
            (
                "imu.gyro_noise_density_rad_s_sqrt_hz",
                self.imu.gyro_noise_density_rad_s_sqrt_hz,
            ),
            ("imu.gyro_bias_std_rad_s", self.imu.gyro_bias_std_rad_s),
            (
                "imu.gyro_bias_walk_rad_s_sqrt_s",
                self.imu.gyro_bias_walk_rad_s_sqrt_s,
            ),
            ("imu.gyro_scale_std", self.imu.gyro_scale_std),
            (
                "imu.accel_noise_density_m_s2_sqrt_hz",
                self.imu.accel_noise_density_m_s2_sqrt_hz,
            ),
            ("imu.accel_bias_std_m_s2", self.imu.accel_bias_std_m_s2),
            (
                "imu.accel_bias_walk_m_s2_sqrt_s",
                self.imu.accel_bias_walk_m_s2_sqrt_s,
            ),
            ("imu.accel_scale_std", self.imu.accel_scale_std),
            (
                "imu.vibration_m_s2_per_m_s",
                self.imu.vibration_m_s2_per_m_s,
            ),
            ("mocap.position_noise_m", self.mocap.position_noise_m),
            (
                "mocap.orientation_noise_rad",
                self.mocap.orientation_noise_rad,
            ),
        ] {
            nonneg(k, v)?;
        }
        pos("imu.gyro_bandwidth_hz", self.imu.gyro_bandwidth_hz)?;
        pos("imu.accel_bandwidth_hz", self.imu.accel_bandwidth_hz)?;
        pos("imu.gyro_range_rad_s", self.imu.gyro_range_rad_s)?;
        pos("imu.accel_range_m_s2", self.imu.accel_range_m_s2)?;
        pos("mocap.rate_hz", self.mocap.rate_hz)?;
        if self.link.baud == 0 {
            return Err(bad("link.baud", "a baud rate > 0"));
        }
        pos("link.status_period_s", self.link.status_period_s)?;
        Ok(())
    }

    /// Removes every random term (`--noise off`): demodulator noise, ambient offset, occlusions,
    /// IMU noise, biases, drifts and scale errors, floor unevenness, reference noise. The ADC's
    /// quantisation and clipping stay (they are deterministic; `optics.adc_bits = 0` removes
    /// quantisation).
    pub fn without_noise(mut self) -> Scenario {
        let o = &mut self.optics;
        o.additive_noise_v = 0.0;
        o.proportional_noise = 0.0;
        o.ambient_offset_v = 0.0;
        o.ambient_offset_std_v = 0.0;
        o.gain_drift_std = 0.0;
        o.occlusion.rate_per_s = 0.0;
        let i = &mut self.imu;
        i.gyro_noise_density_rad_s_sqrt_hz = 0.0;
        i.gyro_bias_std_rad_s = 0.0;
        i.gyro_bias_walk_rad_s_sqrt_s = 0.0;
        i.gyro_scale_std = 0.0;
        i.accel_noise_density_m_s2_sqrt_hz = 0.0;
        i.accel_bias_std_m_s2 = 0.0;
        i.accel_bias_walk_m_s2_sqrt_s = 0.0;
        i.accel_scale_std = 0.0;
        i.vibration_m_s2_per_m_s = 0.0;
        self.floor.tilt_std_rad = 0.0;
        self.mocap.position_noise_m = 0.0;
        self.mocap.orientation_noise_rad = 0.0;
        // Ambient light's shot noise and the random phases of its tones. The hardware units'
        // spreads stay: they are the units, fixed by their seeds, not noise.
        self.ambient = None;
        self
    }

    /// Time between optical frames, µs.
    pub fn optical_period_us(&self) -> u64 {
        if self.optics.multiplexing {
            let slots = self.beacon.leds.len() + usize::from(self.dark_slot());
            (self.optics.slot_ms * 1000.0).round() as u64 * slots as u64
        } else {
            (1e6 / self.optics.frame_rate_hz).round().max(1.0) as u64
        }
    }

    /// Whether the beacon's frame has a dark slot after its LEDs' slots (`beacon.dark_slot`;
    /// absent, only the sample-level twin's has one). Never under frequency division.
    pub fn dark_slot(&self) -> bool {
        self.optics.multiplexing
            && self
                .beacon
                .dark_slot
                .unwrap_or(self.receiver.sample_level != crate::samples::SampleLevel::Off)
    }

    /// World positions of the LEDs, m.
    pub fn led_positions_m(&self) -> Vec<[f64; 3]> {
        let n = self.beacon.leds.len() as f64;
        self.beacon
            .leds
            .iter()
            .enumerate()
            .map(|(i, led)| {
                let x = ((n - 1.0) / 2.0 - i as f64) * self.beacon.led_separation_m;
                [x + led.offset_m[0], led.offset_m[1], led.offset_m[2]]
            })
            .collect()
    }

    /// Resolves a path written in the scenario relative to the scenario's directory.
    pub fn resolve(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }
}

/// Parses scenario text; a top-level `base = "other.toml"` (relative to this file) loads that
/// scenario first and lays this file's keys over it (tables merge key by key, other values
/// replace; a table with a `kind` key, like `[trajectory]`, replaces the base's whole; a table
/// with index keys, like `[beacon.leds.1.pattern]`, merges into those elements of the base's
/// array), so variants only state what differs.
fn parse_with_base(
    text: &str,
    file: &str,
    base_dir: &Path,
    depth: usize,
) -> Result<toml::Table, ScenarioError> {
    let mut table: toml::Table =
        text.parse()
            .map_err(|e: toml::de::Error| ScenarioError::Syntax {
                file: file.to_string(),
                message: e.to_string().trim().to_string(),
            })?;
    let Some(base) = table.remove("base") else {
        return Ok(table);
    };
    let bad = |expected: &str| ScenarioError::Invalid {
        file: file.to_string(),
        key: "base".into(),
        expected: format!("expected {expected}"),
    };
    let toml::Value::String(base) = base else {
        return Err(bad("a path (string) to the base scenario"));
    };
    if depth > 8 {
        return Err(bad("at most 8 levels of `base` (is there a cycle?)"));
    }
    let path = base_dir.join(&base);
    let bfile = path.display().to_string();
    let btext = std::fs::read_to_string(&path).map_err(|source| ScenarioError::Io {
        file: bfile.clone(),
        source,
    })?;
    let bdir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut merged = parse_with_base(&btext, &bfile, &bdir, depth + 1)?;
    merge(&mut merged, table);
    Ok(merged)
}

fn merge(into: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (into.get_mut(&k), v) {
            // A table with a `kind` (the trajectory) is a different variant: replace it whole.
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) if !b.contains_key("kind") => {
                merge(a, b)
            }
            // `[beacon.leds.1.pattern]` over the base's `[[beacon.leds]]`: a table whose keys
            // are indices (counted from 0) merges into those elements of the array.
            (Some(toml::Value::Array(a)), toml::Value::Table(b))
                if b.keys()
                    .all(|i| i.parse::<usize>().is_ok_and(|i| i < a.len())) =>
            {
                for (i, v) in b {
                    let slot = &mut a[i.parse::<usize>().unwrap_or(0)];
                    match (slot, v) {
                        (toml::Value::Table(x), toml::Value::Table(y)) => merge(x, y),
                        (slot, v) => *slot = v,
                    }
                }
            }
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

/// The deserialiser's message without its own trailing "in `key`" line.
fn clean_message(m: &str) -> String {
    m.lines()
        .filter(|l| !l.trim_start().starts_with("in `"))
        .collect::<Vec<_>>()
        .join(" ")
        .trim()
        .to_string()
}

fn one() -> f64 {
    1.0
}

fn default_patch_m() -> f64 {
    0.25
}

fn default_bounces() -> u32 {
    2
}

fn default_gather_grid_m() -> f64 {
    0.1
}

fn default_mains_hz() -> f64 {
    100.0
}

fn path_string(p: &serde_path_to_error::Path) -> String {
    let s = p.to_string();
    if s == "." || s.is_empty() {
        "(top level)".to_string()
    } else {
        s.replace('[', ".").replace(']', "")
    }
}

/// Applies one `a.b.c=VALUE` override to a TOML table. VALUE is parsed as a TOML value
/// (`3`, `2.5`, `true`, `[0.0, 0.9]`, `"text"`); anything that does not parse is a string.
/// Array elements are addressed by index (`beacon.leds.1.tilt_rad=0.4`).
pub fn apply_override(table: &mut toml::Table, arg: &str) -> Result<(), String> {
    let (key, raw) = arg
        .split_once('=')
        .ok_or_else(|| "expected KEY=VALUE".to_string())?;
    let key = key.trim();
    if key.is_empty() {
        return Err("empty key".into());
    }
    let value: toml::Value = match format!("v = {}", raw.trim()).parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.trim().to_string()),
    };
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur: &mut toml::Value = {
        // Work on the root as a Value so tables and arrays are handled alike.
        let first = parts[0];
        if parts.len() == 1 {
            table.insert(first.to_string(), value);
            return Ok(());
        }
        table
            .get_mut(first)
            .ok_or_else(|| format!("no key `{first}` in the scenario"))?
    };
    for (depth, part) in parts.iter().enumerate().skip(1) {
        let last = depth == parts.len() - 1;
        let prefix = parts[..depth].join(".");
        match cur {
            toml::Value::Table(t) => {
                if last {
                    t.insert(part.to_string(), value);
                    return Ok(());
                }
                cur = t
                    .get_mut(*part)
                    .ok_or_else(|| format!("no key `{part}` under `{prefix}`"))?;
            }
            toml::Value::Array(a) => {
                let idx: usize = part.parse().map_err(|_| {
                    format!("`{prefix}` is an array: expected an index, found `{part}`")
                })?;
                let len = a.len();
                let slot = a.get_mut(idx).ok_or_else(|| {
                    format!("`{prefix}` has {len} elements, index {idx} is out of range")
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                cur = slot;
            }
            _ => return Err(format!("`{prefix}` is a value, not a table or array")),
        }
    }
    Ok(())
}
