//! What a Hokuyo scanner is, from its `PP` answer: its steps, its ranges and its scan rate,
//! and the models we know (those the emulator plays).

use std::f64::consts::TAU;

/// A scanner's parameters, as `PP` gives them.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorParameters {
    /// `MODL`: the model's name.
    pub model: String,
    /// `DMIN`: shortest range measured (mm).
    pub min_range_mm: u32,
    /// `DMAX`: longest (mm).
    pub max_range_mm: u32,
    /// `ARES`: steps in a full turn.
    pub steps_per_turn: u32,
    /// `AMIN`: first step measured.
    pub first_step: u32,
    /// `AMAX`: last step measured.
    pub last_step: u32,
    /// `AFRT`: the step straight ahead (x forward, REP-103).
    pub front_step: u32,
    /// `SCAN`: mirror speed (rpm).
    pub rpm: u32,
}

/// A `PP` answer that lacks a field or has one that is not a number.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("PP answer: {0}")]
pub struct ParametersError(pub String);

impl SensorParameters {
    /// Reads the `KEY:value` fields of a `PP` answer.
    pub fn from_fields(fields: &[(String, String)]) -> Result<Self, ParametersError> {
        let get = |key: &str| {
            fields
                .iter()
                .find(|(k, _)| k == key)
                .map(|(_, v)| v.as_str())
                .ok_or_else(|| ParametersError(format!("no {key} field")))
        };
        let number = |key: &str| -> Result<u32, ParametersError> {
            let v = get(key)?;
            // SCAN is written "2400" or, by some firmware, "2400[rpm]".
            let digits: String = v.chars().take_while(char::is_ascii_digit).collect();
            digits
                .parse()
                .map_err(|_| ParametersError(format!("{key} is {v:?}, not a number")))
        };
        let p = Self {
            model: get("MODL")?.to_string(),
            min_range_mm: number("DMIN")?,
            max_range_mm: number("DMAX")?,
            steps_per_turn: number("ARES")?,
            first_step: number("AMIN")?,
            last_step: number("AMAX")?,
            front_step: number("AFRT")?,
            rpm: number("SCAN")?,
        };
        if p.steps_per_turn == 0 || p.last_step < p.first_step || p.rpm == 0 {
            return Err(ParametersError(format!(
                "ARES {}, AMIN {}, AMAX {}, SCAN {} describe no scan",
                p.steps_per_turn, p.first_step, p.last_step, p.rpm
            )));
        }
        Ok(p)
    }

    /// The `KEY:value` fields of its `PP` answer.
    pub fn fields(&self) -> Vec<(&'static str, String)> {
        vec![
            ("MODL", self.model.clone()),
            ("DMIN", self.min_range_mm.to_string()),
            ("DMAX", self.max_range_mm.to_string()),
            ("ARES", self.steps_per_turn.to_string()),
            ("AMIN", self.first_step.to_string()),
            ("AMAX", self.last_step.to_string()),
            ("AFRT", self.front_step.to_string()),
            ("SCAN", self.rpm.to_string()),
        ]
    }

    /// Angle between steps (rad).
    pub fn step_angle(&self) -> f64 {
        TAU / f64::from(self.steps_per_turn)
    }

    /// Bearing of step `step` (rad, counter-clockwise from straight ahead: Hokuyo's steps run
    /// counter-clockwise seen from above, as REP-103 angles do).
    pub fn bearing(&self, step: u32) -> f64 {
        (f64::from(step) - f64::from(self.front_step)) * self.step_angle()
    }

    /// Seconds a turn of the mirror takes, and so between scans.
    pub fn scan_period(&self) -> f64 {
        60.0 / f64::from(self.rpm)
    }

    /// Steps measured.
    pub fn steps(&self) -> usize {
        (self.last_step - self.first_step + 1) as usize
    }

    /// Seconds the mirror takes from the first step measured to the last.
    pub fn sweep_duration(&self) -> f64 {
        self.scan_period() * f64::from(self.last_step - self.first_step)
            / f64::from(self.steps_per_turn)
    }
}

/// The models we know: their parameters, their transport and how their readings are written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Model {
    /// URG-04LX: 4 m (5.6 m reported), 240°, 10 Hz, serial over USB CDC.
    Urg04lx,
    /// UTM-30LX: 30 m (60 m reported), 270°, 40 Hz, USB.
    Utm30lx,
    /// UTM-30LX-EW: as the UTM-30LX, over Ethernet.
    Utm30lxEw,
    /// UST-10LX: 10 m (30 m reported), 270°, 40 Hz, Ethernet.
    Ust10lx,
    /// UST-20LX: 20 m (60 m reported), 270°, 40 Hz, Ethernet.
    Ust20lx,
}

impl Model {
    /// Every model, for listing.
    pub const ALL: [Model; 5] = [
        Model::Urg04lx,
        Model::Utm30lx,
        Model::Utm30lxEw,
        Model::Ust10lx,
        Model::Ust20lx,
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Model::Urg04lx => "urg-04lx",
            Model::Utm30lx => "utm-30lx",
            Model::Utm30lxEw => "utm-30lx-ew",
            Model::Ust10lx => "ust-10lx",
            Model::Ust20lx => "ust-20lx",
        }
    }

    /// The model named `name` (as [`Model::name`] writes it).
    pub fn parse(name: &str) -> Result<Self, String> {
        Model::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(name))
            .ok_or_else(|| {
                let names: Vec<&str> = Model::ALL.iter().map(|m| m.name()).collect();
                format!("unknown Hokuyo model {name:?}: one of {}", names.join(", "))
            })
    }

    /// Its `PP` answer, as the sensors' manuals give it.
    pub fn parameters(self) -> SensorParameters {
        let (model, dmin, dmax, ares, amin, amax, afrt, rpm) = match self {
            Model::Urg04lx => ("URG-04LX", 20, 5600, 1024, 44, 725, 384, 600),
            Model::Utm30lx => ("UTM-30LX", 23, 60000, 1440, 0, 1080, 540, 2400),
            Model::Utm30lxEw => ("UTM-30LX-EW", 23, 60000, 1440, 0, 1080, 540, 2400),
            Model::Ust10lx => ("UST-10LX", 20, 30000, 1440, 0, 1080, 540, 2400),
            Model::Ust20lx => ("UST-20LX", 20, 60000, 1440, 0, 1080, 540, 2400),
        };
        SensorParameters {
            model: model.to_string(),
            min_range_mm: dmin,
            max_range_mm: dmax,
            steps_per_turn: ares,
            first_step: amin,
            last_step: amax,
            front_step: afrt,
            rpm,
        }
    }

    /// The range it is specified to measure reliably (m): its data sheet's, shorter than DMAX.
    pub fn rated_range(self) -> f64 {
        match self {
            Model::Urg04lx => 4.0,
            Model::Utm30lx | Model::Utm30lxEw => 30.0,
            Model::Ust10lx => 10.0,
            Model::Ust20lx => 20.0,
        }
    }

    /// Its range noise, one standard deviation (m): the data sheets' ±30 mm (URG up to 1 m,
    /// UTM and UST up to 10 m) taken as 3σ.
    pub fn range_sigma(self) -> f64 {
        0.01
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pp_answer_reads_back_and_gives_the_geometry() {
        let p = Model::Urg04lx.parameters();
        let fields: Vec<(String, String)> = p
            .fields()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        assert_eq!(SensorParameters::from_fields(&fields).unwrap(), p);
        // URG-04LX: step 384 straight ahead, 44..725 spans about ±120°, 10 scans a second.
        assert!((p.bearing(384)).abs() < 1e-12);
        assert!((p.bearing(44).to_degrees() + 119.53).abs() < 0.01);
        assert!((p.bearing(725).to_degrees() - 119.88).abs() < 0.01);
        assert_eq!(p.steps(), 682);
        assert!((p.scan_period() - 0.1).abs() < 1e-12);
        let utm = Model::Utm30lx.parameters();
        assert_eq!(utm.steps(), 1081);
        assert!((utm.bearing(0).to_degrees() + 135.0).abs() < 1e-9);
        assert!((utm.scan_period() - 0.025).abs() < 1e-12);
    }

    #[test]
    fn a_pp_answer_missing_a_field_or_a_number_is_refused_by_name() {
        let mut fields: Vec<(String, String)> = Model::Utm30lx
            .parameters()
            .fields()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        fields[4].1 = "x".into();
        let e = SensorParameters::from_fields(&fields).unwrap_err();
        assert!(e.0.contains("AMIN"), "{e}");
        fields.remove(4);
        let e = SensorParameters::from_fields(&fields).unwrap_err();
        assert!(e.0.contains("no AMIN"), "{e}");
        assert!(Model::parse("UTM-30LX").is_ok());
        assert!(Model::parse("sick").unwrap_err().contains("urg-04lx"));
    }
}
