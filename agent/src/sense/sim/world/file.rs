//! World files: TOML in metres and radians, parsed strictly (unknown keys are errors), every error
//! naming the file, the line and the key.

use super::occupancy_map::{self, OccupancyMapSpec};
use super::{
    DriveSegment, FloorRegion, Person, Route, Solid, SolidKind, Surface, Texture, TopPlane, Victim,
    World, builtin_world_source,
};
use crate::geom::Pose2;
use crate::sense::Twist;
use crate::sense::sim::reachable::ReachableArea;
use crate::sense::sim::robot::RobotConfig;
use crate::sense::sim::scene::Scene;
use glam::DVec2;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// A world that cannot be loaded, with where and why.
pub type WorldError = crate::config_file::FileError;

/// Loads a world by built-in name (`maze`, `arena`, `lab`), TOML file, or ROS map_server YAML,
/// and checks it against the robot that will drive it.
pub fn load_world(spec: &str, robot: &RobotConfig) -> Result<World, WorldError> {
    if let Some(source) = builtin_world_source(spec) {
        return load_world_from_str(source, &format!("{spec}.toml (built-in)"), None, robot);
    }
    let path = Path::new(spec);
    let file = path.display().to_string();
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext == "yaml" || ext == "yml" {
        let map = occupancy_map::load(path, 1.0, default_wall_surface())?;
        let world = World {
            name: stem(path),
            solids: map,
            victims: Vec::new(),
            people: Vec::new(),
            floor_regions: Vec::new(),
            floor_surface: default_floor_surface(),
            ambient_temperature: 293.15,
            start: Pose2::default(),
            route: None,
            script: Vec::new(),
        };
        let here = Located::new(&file, "", 0);
        check_drivable(&world, robot, &here, &here)?;
        return Ok(world);
    }
    let source = std::fs::read_to_string(path).map_err(|e| WorldError {
        file: file.clone(),
        line: 0,
        key: String::new(),
        message: format!(
            "cannot read the world file ({e}); built-in worlds are {}",
            super::BUILTIN_WORLDS.join(", ")
        ),
    })?;
    let mut world = load_world_from_str(&source, &file, path.parent(), robot)?;
    world.name = stem(path);
    Ok(world)
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("world")
        .to_string()
}

/// Parses and checks world TOML text. `file` names it in errors; `dir` resolves relative paths.
pub fn load_world_from_str(
    source: &str,
    file: &str,
    dir: Option<&Path>,
    robot: &RobotConfig,
) -> Result<World, WorldError> {
    let spec: WorldFile =
        toml::from_str(source).map_err(|e| describe_toml_error(file, source, &e))?;
    build_world(spec, source, file, dir.unwrap_or(Path::new(".")), robot)
}

pub use crate::config_file::describe_toml_error;
use crate::config_file::line_and_column;

/// Where a part of the file is, for errors found after parsing.
pub(crate) struct Located {
    file: String,
    prefix: String,
    line: usize,
}

impl Located {
    pub(crate) fn new(file: &str, prefix: &str, line: usize) -> Self {
        Self {
            file: file.to_string(),
            prefix: prefix.to_string(),
            line,
        }
    }

    pub(crate) fn error(&self, key: &str, message: impl Into<String>) -> WorldError {
        let key = if self.prefix.is_empty() {
            key.to_string()
        } else if key.is_empty() {
            self.prefix.clone()
        } else {
            format!("{}.{key}", self.prefix)
        };
        WorldError {
            file: self.file.clone(),
            line: self.line,
            key,
            message: message.into(),
        }
    }

    pub(crate) fn positive(&self, key: &str, value: f64) -> Result<f64, WorldError> {
        if value.is_finite() && value > 0.0 {
            Ok(value)
        } else {
            Err(self.error(key, format!("must be a positive number, found {value}")))
        }
    }

    fn finite(&self, key: &str, value: f64) -> Result<f64, WorldError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.error(key, format!("must be a finite number, found {value}")))
        }
    }

    fn point(&self, key: &str, p: [f64; 2]) -> Result<DVec2, WorldError> {
        self.finite(key, p[0])?;
        self.finite(key, p[1])?;
        Ok(DVec2::new(p[0], p[1]))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    #[serde(default)]
    #[allow(dead_code)]
    name: Option<String>,
    #[serde(default)]
    #[allow(dead_code)]
    description: Option<String>,
    start: Spanned<StartSpec>,
    #[serde(default)]
    ambient_temperature: Option<f64>,
    #[serde(default)]
    floor: Option<Spanned<SurfaceSpec>>,
    #[serde(default)]
    walls: Vec<Spanned<WallSpec>>,
    #[serde(default)]
    boxes: Vec<Spanned<BoxSpec>>,
    #[serde(default)]
    steps: Vec<Spanned<BoxSpec>>,
    #[serde(default)]
    ramps: Vec<Spanned<RampSpec>>,
    #[serde(default)]
    step_fields: Vec<Spanned<StepFieldSpec>>,
    #[serde(default)]
    stairs: Vec<Spanned<StairSpec>>,
    #[serde(default)]
    tables: Vec<Spanned<TableSpec>>,
    #[serde(default)]
    floor_regions: Vec<Spanned<FloorRegionSpec>>,
    #[serde(default)]
    victims: Vec<Spanned<VictimSpec>>,
    #[serde(default)]
    people: Vec<Spanned<PersonSpec>>,
    #[serde(default)]
    route: Option<Spanned<RouteSpec>>,
    #[serde(default)]
    script: Vec<Spanned<SegmentSpec>>,
    #[serde(default)]
    occupancy_map: Option<Spanned<OccupancyMapSpec>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StartSpec {
    x: f64,
    y: f64,
    #[serde(default)]
    theta: f64,
}

#[derive(Deserialize, Clone, Copy, Default)]
#[serde(rename_all = "lowercase")]
enum TextureSpec {
    #[default]
    Plain,
    Checker,
    Bricks,
    Noise,
    Stripes,
}

/// How a surface looks, as written in a world file.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct SurfaceSpec {
    color: [u8; 3],
    #[serde(default)]
    texture: TextureSpec,
    #[serde(default)]
    color2: Option<[u8; 3]>,
    #[serde(default)]
    scale: Option<f64>,
}

impl SurfaceSpec {
    pub(crate) fn to_surface(&self, at: &Located) -> Result<Surface, WorldError> {
        let scale = self.scale.unwrap_or(0.25);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(at.error("surface.scale", format!("must be positive, found {scale}")));
        }
        let color2 = self.color2.unwrap_or_else(|| {
            let [r, g, b] = self.color;
            [r / 2 + 20, g / 2 + 20, b / 2 + 20]
        });
        Ok(Surface {
            texture: match self.texture {
                TextureSpec::Plain => Texture::Plain,
                TextureSpec::Checker => Texture::Checker,
                TextureSpec::Bricks => Texture::Bricks,
                TextureSpec::Noise => Texture::Noise,
                TextureSpec::Stripes => Texture::Stripes,
            },
            color: self.color,
            color2,
            scale,
        })
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WallSpec {
    points: Vec<[f64; 2]>,
    #[serde(default = "default_wall_thickness")]
    thickness: f64,
    #[serde(default = "default_wall_height")]
    height: f64,
    #[serde(default)]
    surface: Option<SurfaceSpec>,
}

fn default_wall_thickness() -> f64 {
    0.1
}

fn default_wall_height() -> f64 {
    1.2
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxSpec {
    center: [f64; 2],
    size: [f64; 2],
    #[serde(default)]
    yaw: f64,
    height: f64,
    #[serde(default)]
    surface: Option<SurfaceSpec>,
}

#[derive(Deserialize, Clone, Copy, Default, PartialEq)]
enum AscentSpec {
    #[default]
    #[serde(rename = "+x")]
    PlusX,
    #[serde(rename = "-x")]
    MinusX,
    #[serde(rename = "+y")]
    PlusY,
    #[serde(rename = "-y")]
    MinusY,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RampSpec {
    center: [f64; 2],
    /// Length along the ramp's own x, width along its y (m).
    size: [f64; 2],
    #[serde(default)]
    yaw: f64,
    /// Angle to the horizontal (rad).
    slope: f64,
    /// Direction of ascent in the ramp's own frame.
    #[serde(default)]
    ascent: AscentSpec,
    /// Height of the low edge (m).
    #[serde(default)]
    base: f64,
    #[serde(default)]
    surface: Option<SurfaceSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StepFieldSpec {
    center: [f64; 2],
    size: [f64; 2],
    #[serde(default)]
    yaw: f64,
    /// Block heights (m), rows along the field's y, columns along its x.
    heights: Vec<Vec<f64>>,
    #[serde(default)]
    surface: Option<SurfaceSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StairSpec {
    /// Middle of the bottom edge of the first step (m).
    start: [f64; 2],
    /// Direction of ascent (rad).
    #[serde(default)]
    yaw: f64,
    width: f64,
    steps: u32,
    rise: f64,
    run: f64,
    #[serde(default)]
    surface: Option<SurfaceSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TableSpec {
    center: [f64; 2],
    size: [f64; 2],
    #[serde(default)]
    yaw: f64,
    #[serde(default = "default_table_height")]
    height: f64,
    #[serde(default = "default_table_top")]
    top_thickness: f64,
    #[serde(default = "default_table_leg")]
    leg_size: f64,
    #[serde(default)]
    surface: Option<SurfaceSpec>,
}

fn default_table_height() -> f64 {
    0.75
}

fn default_table_top() -> f64 {
    0.04
}

fn default_table_leg() -> f64 {
    0.05
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FloorRegionSpec {
    polygon: Vec<[f64; 2]>,
    slip: f64,
    #[serde(default)]
    color: Option<[u8; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct VictimSpec {
    #[serde(default)]
    name: Option<String>,
    position: [f64; 2],
    #[serde(default)]
    z: f64,
    #[serde(default = "default_victim_height")]
    height: f64,
    #[serde(default = "default_victim_radius")]
    radius: f64,
    #[serde(default = "default_victim_colors")]
    colors: [[u8; 3]; 2],
    #[serde(default = "default_victim_temperature")]
    temperature: f64,
}

fn default_victim_height() -> f64 {
    0.5
}

fn default_victim_radius() -> f64 {
    0.15
}

fn default_victim_colors() -> [[u8; 3]; 2] {
    [[40, 70, 160], [225, 180, 150]]
}

fn default_victim_temperature() -> f64 {
    310.15
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PersonSpec {
    from: [f64; 2],
    to: [f64; 2],
    #[serde(default = "default_person_speed")]
    speed: f64,
    #[serde(default = "default_person_radius")]
    radius: f64,
    #[serde(default = "default_person_height")]
    height: f64,
    #[serde(default)]
    phase: f64,
    #[serde(default)]
    color: Option<[u8; 3]>,
    #[serde(default = "default_person_temperature")]
    temperature: f64,
}

fn default_person_speed() -> f64 {
    0.8
}

fn default_person_radius() -> f64 {
    0.25
}

fn default_person_height() -> f64 {
    1.7
}

fn default_person_temperature() -> f64 {
    306.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RouteSpec {
    waypoints: Vec<[f64; 2]>,
    #[serde(default = "default_true")]
    repeat: bool,
    #[serde(default = "default_route_speed")]
    speed: f64,
}

fn default_true() -> bool {
    true
}

fn default_route_speed() -> f64 {
    0.35
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentSpec {
    duration: f64,
    #[serde(default)]
    linear: f64,
    #[serde(default)]
    angular: f64,
}

pub(crate) fn default_wall_surface() -> Surface {
    Surface {
        texture: Texture::Bricks,
        color: [176, 92, 68],
        color2: [205, 200, 190],
        scale: 0.25,
    }
}

fn default_floor_surface() -> Surface {
    Surface {
        texture: Texture::Noise,
        color: [150, 145, 135],
        color2: [110, 105, 98],
        scale: 0.15,
    }
}

fn line_of(source: &str, offset: usize) -> usize {
    line_and_column(source, offset).0
}

fn build_world(
    spec: WorldFile,
    source: &str,
    file: &str,
    dir: &Path,
    robot: &RobotConfig,
) -> Result<World, WorldError> {
    let at = |prefix: &str, offset: usize| Located::new(file, prefix, line_of(source, offset));
    let surface_or = |s: &Option<SurfaceSpec>, prefix: &str, line: usize, default: Surface| {
        s.as_ref().map_or(Ok(default), |s| {
            s.to_surface(&Located::new(file, prefix, line))
        })
    };
    let ambient = spec.ambient_temperature.unwrap_or(293.15);
    let mut solids = Vec::new();

    for (i, wall) in spec.walls.iter().enumerate() {
        let here = at(&format!("walls[{i}]"), wall.span().start);
        let w = wall.get_ref();
        let thickness = here.positive("thickness", w.thickness)?;
        let height = here.positive("height", w.height)?;
        let surface = surface_or(&w.surface, &here.prefix, here.line, default_wall_surface())?;
        if w.points.len() < 2 {
            return Err(here.error("points", "a wall needs at least two points"));
        }
        for pair in w.points.windows(2) {
            let a = here.point("points", pair[0])?;
            let b = here.point("points", pair[1])?;
            let length = (b - a).length();
            if length < 1e-6 {
                return Err(here.error("points", "two consecutive points are the same"));
            }
            // Extend each segment by half the thickness at both ends so that corners close.
            let dir = (b - a) / length;
            solids.push(Solid::rectangle(
                SolidKind::Wall,
                (a + b) / 2.0,
                DVec2::new(length + thickness, thickness),
                dir.y.atan2(dir.x),
                height,
                surface,
                ambient,
            ));
        }
    }

    for (list, kind, name) in [
        (&spec.boxes, SolidKind::Box, "boxes"),
        (&spec.steps, SolidKind::Step, "steps"),
    ] {
        for (i, item) in list.iter().enumerate() {
            let here = at(&format!("{name}[{i}]"), item.span().start);
            let b = item.get_ref();
            let center = here.point("center", b.center)?;
            let length = here.positive("size", b.size[0])?;
            let width = here.positive("size", b.size[1])?;
            let height = here.positive("height", b.height)?;
            let default = Surface {
                texture: Texture::Noise,
                color: [160, 120, 70],
                color2: [120, 85, 50],
                scale: 0.08,
            };
            let surface = surface_or(&b.surface, &here.prefix, here.line, default)?;
            solids.push(Solid::rectangle(
                kind,
                center,
                DVec2::new(length, width),
                here.finite("yaw", b.yaw)?,
                height,
                surface,
                ambient,
            ));
        }
    }

    for (i, item) in spec.ramps.iter().enumerate() {
        let here = at(&format!("ramps[{i}]"), item.span().start);
        let r = item.get_ref();
        let center = here.point("center", r.center)?;
        let length = here.positive("size", r.size[0])?;
        let width = here.positive("size", r.size[1])?;
        let slope = here.positive("slope", r.slope)?;
        if slope >= std::f64::consts::FRAC_PI_2 {
            return Err(here.error("slope", "must be below π/2 (radians, not degrees)"));
        }
        if slope > robot.max_climb_slope {
            return Err(here.error(
                "slope",
                format!(
                    "{:.1}° is steeper than the robot can climb ({:.1}°, robot.max_climb_slope)",
                    slope.to_degrees(),
                    robot.max_climb_slope.to_degrees()
                ),
            ));
        }
        let base = here.finite("base", r.base)?;
        if base < 0.0 {
            return Err(here.error("base", "a ramp cannot start below the floor"));
        }
        let yaw = here.finite("yaw", r.yaw)?;
        let mut solid = Solid::rectangle(
            SolidKind::Ramp,
            center,
            DVec2::new(length, width),
            yaw,
            1.0,
            surface_or(
                &r.surface,
                &here.prefix,
                here.line,
                Surface {
                    texture: Texture::Checker,
                    color: [120, 120, 125],
                    color2: [90, 90, 95],
                    scale: 0.2,
                },
            )?,
            ambient,
        );
        // Ascent direction in the world and the distance from centre to the low edge.
        let (local_dir, half) = match r.ascent {
            AscentSpec::PlusX => (DVec2::X, length / 2.0),
            AscentSpec::MinusX => (-DVec2::X, length / 2.0),
            AscentSpec::PlusY => (DVec2::Y, width / 2.0),
            AscentSpec::MinusY => (-DVec2::Y, width / 2.0),
        };
        let dir = Pose2::new(0.0, 0.0, yaw).transform_point(local_dir);
        let grad = dir * slope.tan();
        // z = base + grad·(p − low_edge_point), with the low edge at centre − dir·half.
        let low = center - dir * half;
        solid.top = TopPlane {
            z0: base - grad.dot(low),
            gx: grad.x,
            gy: grad.y,
        };
        solids.push(solid);
    }

    for (i, item) in spec.step_fields.iter().enumerate() {
        let here = at(&format!("step_fields[{i}]"), item.span().start);
        let f = item.get_ref();
        let center = here.point("center", f.center)?;
        let sx = here.positive("size", f.size[0])?;
        let sy = here.positive("size", f.size[1])?;
        let rows = f.heights.len();
        let cols = f.heights.first().map_or(0, Vec::len);
        if rows == 0 || cols == 0 || f.heights.iter().any(|r| r.len() != cols) {
            return Err(here.error(
                "heights",
                "must be a non-empty table of rows of equal length",
            ));
        }
        let surface = surface_or(
            &f.surface,
            &here.prefix,
            here.line,
            Surface {
                texture: Texture::Noise,
                color: [150, 110, 65],
                color2: [100, 70, 40],
                scale: 0.05,
            },
        )?;
        let pose = Pose2::new(center.x, center.y, here.finite("yaw", f.yaw)?);
        let (cw, ch) = (sx / cols as f64, sy / rows as f64);
        for (r, row) in f.heights.iter().enumerate() {
            for (c, &h) in row.iter().enumerate() {
                let h = here.positive("heights", h)?;
                let local = DVec2::new(
                    -sx / 2.0 + (c as f64 + 0.5) * cw,
                    -sy / 2.0 + (r as f64 + 0.5) * ch,
                );
                solids.push(Solid::rectangle(
                    SolidKind::Step,
                    pose.transform_point(local),
                    DVec2::new(cw, ch),
                    pose.theta,
                    h,
                    surface,
                    ambient,
                ));
            }
        }
    }

    for (i, item) in spec.stairs.iter().enumerate() {
        let here = at(&format!("stairs[{i}]"), item.span().start);
        let s = item.get_ref();
        let start = here.point("start", s.start)?;
        let width = here.positive("width", s.width)?;
        let rise = here.positive("rise", s.rise)?;
        let run = here.positive("run", s.run)?;
        if s.steps == 0 {
            return Err(here.error("steps", "a staircase needs at least one step"));
        }
        let surface = surface_or(
            &s.surface,
            &here.prefix,
            here.line,
            Surface {
                texture: Texture::Stripes,
                color: [180, 180, 170],
                color2: [150, 150, 140],
                scale: rise,
            },
        )?;
        let pose = Pose2::new(start.x, start.y, here.finite("yaw", s.yaw)?);
        for k in 0..s.steps {
            let center = pose.transform_point(DVec2::new((k as f64 + 0.5) * run, 0.0));
            solids.push(Solid::rectangle(
                SolidKind::Stair,
                center,
                DVec2::new(run, width),
                pose.theta,
                rise * f64::from(k + 1),
                surface,
                ambient,
            ));
        }
    }

    for (i, item) in spec.tables.iter().enumerate() {
        let here = at(&format!("tables[{i}]"), item.span().start);
        let t = item.get_ref();
        let center = here.point("center", t.center)?;
        let length = here.positive("size", t.size[0])?;
        let width = here.positive("size", t.size[1])?;
        let height = here.positive("height", t.height)?;
        let top = here.positive("top_thickness", t.top_thickness)?;
        let leg = here.positive("leg_size", t.leg_size)?;
        if top >= height || 2.0 * leg >= length.min(width) {
            return Err(here.error("", "legs or top do not fit the table's size"));
        }
        let surface = surface_or(
            &t.surface,
            &here.prefix,
            here.line,
            Surface {
                texture: Texture::Noise,
                color: [185, 150, 105],
                color2: [150, 115, 75],
                scale: 0.1,
            },
        )?;
        let yaw = here.finite("yaw", t.yaw)?;
        let mut slab = Solid::rectangle(
            SolidKind::Furniture,
            center,
            DVec2::new(length, width),
            yaw,
            height,
            surface,
            ambient,
        );
        slab.z_bottom = height - top;
        solids.push(slab);
        let pose = Pose2::new(center.x, center.y, yaw);
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let local = DVec2::new(sx * (length / 2.0 - leg), sy * (width / 2.0 - leg));
            solids.push(Solid::rectangle(
                SolidKind::Furniture,
                pose.transform_point(local),
                DVec2::new(leg, leg),
                yaw,
                height - top,
                surface,
                ambient,
            ));
        }
    }

    let mut victims = Vec::new();
    for (i, item) in spec.victims.iter().enumerate() {
        let here = at(&format!("victims[{i}]"), item.span().start);
        let v = item.get_ref();
        let victim = Victim {
            name: v
                .name
                .clone()
                .unwrap_or_else(|| format!("victim {}", i + 1)),
            position: here.point("position", v.position)?,
            z: here.finite("z", v.z)?,
            height: here.positive("height", v.height)?,
            radius: here.positive("radius", v.radius)?,
            colors: v.colors,
            temperature: here.positive("temperature", v.temperature)?,
        };
        if victim.z < 0.0 {
            return Err(here.error("z", "a victim cannot be below the floor"));
        }
        solids.push(Solid::cylinder(
            SolidKind::Victim(i),
            victim.position,
            victim.radius,
            victim.z,
            victim.z + victim.height,
            Surface {
                texture: Texture::Stripes,
                color: victim.colors[0],
                color2: victim.colors[1],
                scale: victim.height / 2.0,
            },
            victim.temperature,
        ));
        victims.push(victim);
    }

    let mut people = Vec::new();
    for (i, item) in spec.people.iter().enumerate() {
        let here = at(&format!("people[{i}]"), item.span().start);
        let p = item.get_ref();
        let phase = here.finite("phase", p.phase)?;
        if !(0.0..=1.0).contains(&phase) {
            return Err(here.error("phase", "must be between 0 and 1"));
        }
        people.push(Person {
            from: here.point("from", p.from)?,
            to: here.point("to", p.to)?,
            speed: here.finite("speed", p.speed)?.abs(),
            radius: here.positive("radius", p.radius)?,
            height: here.positive("height", p.height)?,
            phase,
            surface: Surface {
                texture: Texture::Stripes,
                color: p.color.unwrap_or([70, 110, 60]),
                color2: [200, 160, 130],
                scale: p.height * 0.8,
            },
            temperature: here.positive("temperature", p.temperature)?,
        });
    }

    let mut floor_regions = Vec::new();
    for (i, item) in spec.floor_regions.iter().enumerate() {
        let here = at(&format!("floor_regions[{i}]"), item.span().start);
        let r = item.get_ref();
        if r.polygon.len() < 3 {
            return Err(here.error("polygon", "a region needs at least three corners"));
        }
        let polygon = r
            .polygon
            .iter()
            .map(|p| here.point("polygon", *p))
            .collect::<Result<Vec<_>, _>>()?;
        let slip = here.finite("slip", r.slip)?;
        if !(0.0..=1.0).contains(&slip) {
            return Err(here.error(
                "slip",
                format!("must be between 0 (dry) and 1 (ice), found {slip}"),
            ));
        }
        floor_regions.push(FloorRegion {
            polygon,
            slip,
            color: r.color,
        });
    }

    let route = match &spec.route {
        None => None,
        Some(item) => {
            let here = at("route", item.span().start);
            let r = item.get_ref();
            if r.waypoints.is_empty() {
                return Err(here.error("waypoints", "a route needs at least one waypoint"));
            }
            Some(Route {
                waypoints: r
                    .waypoints
                    .iter()
                    .map(|p| here.point("waypoints", *p))
                    .collect::<Result<_, _>>()?,
                repeat: r.repeat,
                speed: here.positive("speed", r.speed)?,
            })
        }
    };

    let mut script = Vec::new();
    for (i, item) in spec.script.iter().enumerate() {
        let here = at(&format!("script[{i}]"), item.span().start);
        let s = item.get_ref();
        script.push(DriveSegment {
            duration: here.positive("duration", s.duration)?,
            twist: Twist {
                linear: here.finite("linear", s.linear)?,
                angular: here.finite("angular", s.angular)?,
            },
        });
    }

    if let Some(item) = &spec.occupancy_map {
        let here = at("occupancy_map", item.span().start);
        let m = item.get_ref();
        let height = here.positive("wall_height", m.wall_height)?;
        let surface = surface_or(
            &m.surface,
            "occupancy_map",
            here.line,
            default_wall_surface(),
        )?;
        let yaml: PathBuf = dir.join(&m.yaml);
        solids.extend(occupancy_map::load(&yaml, height, surface)?);
    }

    let floor_surface = match &spec.floor {
        None => default_floor_surface(),
        Some(item) => surface_or(
            &Some(item.get_ref().clone()),
            "floor",
            line_of(source, item.span().start),
            default_floor_surface(),
        )?,
    };

    let start_here = at("start", spec.start.span().start);
    let s = spec.start.get_ref();
    let start = Pose2::new(
        start_here.finite("x", s.x)?,
        start_here.finite("y", s.y)?,
        start_here.finite("theta", s.theta)?,
    );

    let world = World {
        name: file.to_string(),
        solids,
        victims,
        people,
        floor_regions,
        floor_surface,
        ambient_temperature: ambient,
        start,
        route,
        script,
    };
    check_drivable(&world, robot, &start_here, &at("", 0))?;
    Ok(world)
}

/// Largest extent of a world (m): beyond it, grids would not fit in memory (and the file is
/// most likely written in millimetres).
const MAX_EXTENT: f64 = 1000.0;

/// The world must be of a sane size, the start pose free, and the robot must have room to move.
fn check_drivable(
    world: &World,
    robot: &RobotConfig,
    start: &Located,
    whole: &Located,
) -> Result<(), WorldError> {
    let (lo, hi) = world.bounds();
    let extent = (hi - lo).max_element();
    if extent.is_nan() || extent > MAX_EXTENT {
        return Err(whole.error(
            "",
            format!(
                "the world spans {extent:.0} m, more than {MAX_EXTENT} m: are its lengths in metres?"
            ),
        ));
    }
    let scene = Scene::new(world);
    let p = world.start.position();
    let ground = TopPlane::flat(scene.ground_height(p, robot.max_step_height));
    if let Some(kind) = scene.footprint_obstacle(p, robot.footprint_radius, &ground, robot) {
        return Err(start.error(
            "",
            format!(
                "the start pose ({:.2}, {:.2}) puts the robot (radius {:.2} m) inside an obstacle ({:?})",
                p.x, p.y, robot.footprint_radius, kind
            ),
        ));
    }
    let reachable = ReachableArea::compute(world, &scene, robot);
    let footprint_area = std::f64::consts::PI * robot.footprint_radius.powi(2);
    if reachable.area() < footprint_area {
        return Err(whole.error(
            "",
            format!(
                "the world has no free space: the robot can reach only {:.2} m² from the start",
                reachable.area()
            ),
        ));
    }
    Ok(())
}
