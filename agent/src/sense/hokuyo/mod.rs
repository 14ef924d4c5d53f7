//! Hokuyo scanning lasers over SCIP 2.0 (URG-04LX, UTM-30LX, UST-10LX/20LX, UTM-30LX-EW): the
//! protocol as bytes, the models, the sensor clock mapped onto the host's, the driver that
//! streams scans to the robot loop, and an emulator of a sensor for tests and for trying the
//! robot without one.

pub mod clock;
pub mod driver;
pub mod emulator;
pub mod model;
pub mod scip;
