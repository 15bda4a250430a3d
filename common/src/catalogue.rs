//! The module catalogue: the five module types, their boxes, masses,
//! connection faces, solar panels and servo hinge, and the lab inventory.
//!
//! Numbers come from `docs/model.md` §1-2 and §6. Every module has its own frame:
//! the origin is the centre of its male face and +z points from that face
//! into the module, so a child placed on a parent's female face takes the
//! face's frame (z = outward normal) turned by its orientation. The base has
//! no male face; its frame is the world.
//!
//! Where docs/model.md gives outer sizes only, the split into boxes and masses is
//! ours (marked *ours* below) and chosen so that (a) a servo's bracket never
//! touches its own chassis over the whole ±90° range and (b) a module on one
//! of the base's tilted sites clears the base body.

use crate::geometry::{Obb, Pose, frame, pose};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::fmt;
use std::str::FromStr;
use std::sync::LazyLock;

/// The five kinds of module.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModuleKind {
    Base,
    Cube,
    Servo,
    Solar,
    Flower,
}

impl ModuleKind {
    pub const ALL: [ModuleKind; 5] = [
        ModuleKind::Base,
        ModuleKind::Cube,
        ModuleKind::Servo,
        ModuleKind::Solar,
        ModuleKind::Flower,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ModuleKind::Base => "base",
            ModuleKind::Cube => "cube",
            ModuleKind::Servo => "servo",
            ModuleKind::Solar => "solar",
            ModuleKind::Flower => "flower",
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }

    /// The catalogue entry for this kind.
    pub fn spec(self) -> &'static ModuleSpec {
        &CATALOGUE[self.index()]
    }

    /// Whether a state of this kind carries a controller network: a
    /// servo's drives its hinge, a flower's its petals' actuator.
    pub fn has_controller(self) -> bool {
        matches!(self, ModuleKind::Servo | ModuleKind::Flower)
    }

    /// Number of female faces, i.e. the most rules a state of this kind can hold.
    pub fn female_faces(self) -> usize {
        self.spec().faces.len()
    }
}

impl fmt::Display for ModuleKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ModuleKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ModuleKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!("unknown module kind {s:?}; expected base, cube, servo, solar or flower")
            })
    }
}

/// Which rigid part of a module a shape or face belongs to. A servo has
/// two: its chassis stays with the parent, its bracket turns with the
/// shaft. A flower has six: its hub and five petals, each on its own hinge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// Rigidly joined to the face the module hangs on.
    Fixed,
    /// A servo's U bracket, turning about the hinge.
    Bracket,
    /// A flower's petal (0-4), turning about its hinge on the hub.
    Petal(u8),
}

/// One box of a module, in the module frame.
#[derive(Clone, Debug)]
pub struct ShapeSpec {
    pub name: &'static str,
    pub part: Part,
    pub local: Obb,
    pub mass: f64,
    /// The light-harvesting surface of a solar panel or petal.
    pub is_panel: bool,
}

/// A female connection face: its frame has z along the outward normal and
/// x along the face's reference direction (orientation 0).
#[derive(Clone, Debug)]
pub struct FaceSpec {
    pub name: &'static str,
    pub part: Part,
    pub frame: Pose,
}

/// A solar surface: `frame` sits at the surface centre with z the normal;
/// `ray_origins` are where its 5 rays start, in the module frame.
#[derive(Clone, Debug)]
pub struct PanelSpec {
    pub part: Part,
    pub frame: Pose,
    pub ray_origins: [Point3<f64>; 5],
}

/// What drives a hinge.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// A Dynamixel servo on the bus, driven by its state's network.
    #[default]
    Servo,
    /// Petal `i` (0-4) of a flower: the flower's one actuator, driven by
    /// its state's network, opens all five together (docs/model.md §2).
    Petal(u8),
}

impl JointKind {
    pub fn is_servo(&self) -> bool {
        *self == JointKind::Servo
    }
}

/// A hinge in the module frame: `part` turns about `axis` through `anchor`.
#[derive(Clone, Copy, Debug)]
pub struct JointSpec {
    pub kind: JointKind,
    pub part: Part,
    pub anchor: Point3<f64>,
    pub axis: Vector3<f64>,
    /// The hinge frame's rotation in the module frame (its x along the
    /// axis), or None where the module frame's x already is the axis.
    pub rotation: Option<nalgebra::UnitQuaternion<f64>>,
    /// Range, rad.
    pub lower_limit: f64,
    pub upper_limit: f64,
    /// The motor's torque cap on this hinge, N·m, and its speed, rad/s.
    pub max_torque: f64,
    pub max_speed: f64,
}

/// Everything the system knows about one kind of module.
#[derive(Clone, Debug)]
pub struct ModuleSpec {
    pub kind: ModuleKind,
    pub shapes: Vec<ShapeSpec>,
    pub faces: Vec<FaceSpec>,
    pub panels: Vec<PanelSpec>,
    /// Its hinges: a servo's one, a flower's five petals'.
    pub joints: Vec<JointSpec>,
    /// How many of this module exist in the lab (docs/model.md §1).
    pub inventory: u32,
}

impl ModuleSpec {
    pub fn mass(&self) -> f64 {
        self.shapes.iter().map(|s| s.mass).sum()
    }

    /// Looks a female face up by name.
    pub fn face_index(&self, name: &str) -> Option<usize> {
        self.faces.iter().position(|f| f.name == name)
    }
}

/// The servo's limits (docs/model.md §2).
pub mod servo {
    /// Range of motion either side of centre, rad (±90°).
    pub const ANGLE_LIMIT: f64 = std::f64::consts::FRAC_PI_2;
    /// Torque limit of the simulated motor, N·m.
    pub const MAX_TORQUE: f64 = 1.5;
    /// Speed limit, rad/s (300°/s).
    pub const MAX_SPEED: f64 = 5.236;
    /// Height of the hinge above the mounting face, m.
    pub const HINGE_HEIGHT: f64 = 0.045;
    /// The motor's back-EMF as a damping on the joint, N·m·s/rad: a DC
    /// motor driven at a set voltage gives a torque that falls linearly
    /// with speed, from its stall torque at rest to none at its no-load
    /// speed, so its slope is stall torque over no-load speed. The AX-18A
    /// stalls at 1.8 N·m and runs 97 rpm unloaded at 12 V (ROBOTIS
    /// e-manual, AX-18A specifications): 1.8 / (97 · 2π / 60).
    pub const BACK_EMF: f64 = 1.8 / (97.0 * 2.0 * std::f64::consts::PI / 60.0);
}

/// The flower's petal actuator and sizes (docs/model.md §1-2; all ours).
///
/// One micro servo (the SG90 class: 1.8 kgf·cm = 0.176 N·m at 4.8 V,
/// 0.1 s per 60° = 10.47 rad/s) opens the five petals together through a
/// linkage. Each petal is simulated on its own hinge with a fifth of that
/// torque, all five driven by the same command: without an obstruction
/// they move as one. The worst gravity load, all five petals held
/// horizontal, is 5 × 0.010 kg × 9.81 m/s² × 0.032 m = 0.016 N·m, a
/// tenth of the torque.
pub mod flower {
    /// The actuator's torque, N·m (each petal's hinge gets a fifth).
    pub const ACTUATOR_TORQUE: f64 = 0.176;
    /// Its speed, rad/s (0.1 s per 60°).
    pub const MAX_SPEED: f64 = 10.47;
    /// Closed (0: petals upright, panels facing in) to fully open (π/2:
    /// petals flat, panels facing up), rad.
    pub const OPEN: f64 = std::f64::consts::FRAC_PI_2;
    pub const PETALS: usize = 5;
    /// Hub 55 × 55 × 30 mm of 0.080 kg.
    pub const HUB_HEIGHT: f64 = 0.030;
    /// Petal 64 × 37 × 3 mm (the SP3-37 panel) of 0.010 kg.
    pub const PETAL_SIZE: [f64; 3] = [0.064, 0.037, 0.003];
}

/// Solar panel sizes (docs/model.md §1, §6).
pub mod solar {
    pub const PLATE_THICKNESS: f64 = 0.005;
    pub const PANEL_GAP: f64 = 0.0031;
    pub const PANEL_SIZE: [f64; 3] = [0.141, 0.124, 0.006];
    /// Rays start this far above the panel surface.
    pub const RAY_LIFT: f64 = 0.0035;
    /// In-plane offsets of the four outer rays.
    pub const RAY_OFFSET: [f64; 2] = [0.0635, 0.0558];
}

const FACE: f64 = 0.055;
const HALF_FACE: f64 = FACE / 2.0;

fn x() -> Vector3<f64> {
    Vector3::x()
}
fn y() -> Vector3<f64> {
    Vector3::y()
}
fn z() -> Vector3<f64> {
    Vector3::z()
}

fn face(
    name: &'static str,
    part: Part,
    at: [f64; 3],
    normal: Vector3<f64>,
    tangent: Vector3<f64>,
) -> FaceSpec {
    FaceSpec {
        name,
        part,
        frame: frame(Point3::from(at), normal, tangent),
    }
}

fn shape(name: &'static str, part: Part, centre: [f64; 3], size: [f64; 3], mass: f64) -> ShapeSpec {
    ShapeSpec {
        name,
        part,
        local: Obb::aligned(centre, [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0]),
        mass,
        is_panel: false,
    }
}

fn base() -> ModuleSpec {
    // Body 0.13 × 0.07 × 0.0275 centred at z = 0 (docs/model.md). The pedestal
    // under the flat site is ours: 35 mm square, narrow enough that modules
    // on the tilted sites clear it.
    let pedestal_bottom = 0.0275 / 2.0;
    let pedestal_top = 0.055;
    let (sin45, cos45) = (libm::sin(FRAC_PI_4), libm::cos(FRAC_PI_4));
    let tilt = |sign: f64| Vector3::new(sign * sin45, 0.0, cos45);
    let tilted_tangent = |sign: f64| Vector3::new(cos45, 0.0, -sign * sin45);
    ModuleSpec {
        kind: ModuleKind::Base,
        shapes: vec![
            shape(
                "body",
                Part::Fixed,
                [0.0, 0.0, 0.0],
                [0.13, 0.07, 0.0275],
                0.0,
            ),
            shape(
                "pedestal",
                Part::Fixed,
                [0.0, 0.0, (pedestal_bottom + pedestal_top) / 2.0],
                [0.035, 0.035, pedestal_top - pedestal_bottom],
                0.0,
            ),
        ],
        faces: vec![
            // Site 0 tilted −45° about y, site 1 flat, site 2 tilted +45°.
            face(
                "site0",
                Part::Fixed,
                [-0.045, 0.0, 0.035],
                tilt(-1.0),
                tilted_tangent(-1.0),
            ),
            face("site1", Part::Fixed, [0.0, 0.0, 0.055], z(), x()),
            face(
                "site2",
                Part::Fixed,
                [0.045, 0.0, 0.035],
                tilt(1.0),
                tilted_tangent(1.0),
            ),
        ],
        panels: vec![],
        joints: vec![],
        inventory: 1,
    }
}

fn cube() -> ModuleSpec {
    ModuleSpec {
        kind: ModuleKind::Cube,
        shapes: vec![shape(
            "cube",
            Part::Fixed,
            [0.0, 0.0, HALF_FACE],
            [FACE; 3],
            0.300,
        )],
        faces: vec![
            face("top", Part::Fixed, [0.0, 0.0, FACE], z(), x()),
            face("left", Part::Fixed, [0.0, HALF_FACE, HALF_FACE], y(), z()),
            face(
                "right",
                Part::Fixed,
                [0.0, -HALF_FACE, HALF_FACE],
                -y(),
                z(),
            ),
            face("front", Part::Fixed, [HALF_FACE, 0.0, HALF_FACE], x(), z()),
            face("back", Part::Fixed, [-HALF_FACE, 0.0, HALF_FACE], -x(), z()),
        ],
        panels: vec![],
        joints: vec![],
        inventory: 1,
    }
}

fn servo_module() -> ModuleSpec {
    // Chassis: mounting plate 55 × 55 × 3 and the servo body 32 × 36 × 58
    // (x along the hinge axis). Bracket (ours): a 55 × 55 × 3 top plate
    // whose outer face is 80 mm above the mounting face (the paper's module
    // height) and two 3 mm legs just outside the body along the axis. The
    // female side faces are the legs' outer faces, centred on the axis.
    // Masses (ours) split the 0.165 kg: chassis 0.125, bracket 0.040.
    let plate = 0.003;
    let body_top = plate + 0.058;
    let top_plate_bottom = 0.077;
    let top = 0.080;
    let leg_inner = 0.0175;
    let leg_outer = leg_inner + 0.003;
    let leg_bottom = 0.030;
    let hinge = servo::HINGE_HEIGHT;
    let leg_centre_z = (leg_bottom + top_plate_bottom) / 2.0;
    let leg_size = [0.003, 0.036, top_plate_bottom - leg_bottom];
    let leg_x = (leg_inner + leg_outer) / 2.0;
    ModuleSpec {
        kind: ModuleKind::Servo,
        shapes: vec![
            shape(
                "mounting_plate",
                Part::Fixed,
                [0.0, 0.0, plate / 2.0],
                [FACE, FACE, plate],
                0.010,
            ),
            shape(
                "servo_body",
                Part::Fixed,
                [0.0, 0.0, (plate + body_top) / 2.0],
                [0.032, 0.036, 0.058],
                0.115,
            ),
            shape(
                "bracket_top",
                Part::Bracket,
                [0.0, 0.0, (top_plate_bottom + top) / 2.0],
                [FACE, FACE, top - top_plate_bottom],
                0.020,
            ),
            shape(
                "bracket_leg_right",
                Part::Bracket,
                [leg_x, 0.0, leg_centre_z],
                leg_size,
                0.010,
            ),
            shape(
                "bracket_leg_left",
                Part::Bracket,
                [-leg_x, 0.0, leg_centre_z],
                leg_size,
                0.010,
            ),
        ],
        faces: vec![
            face("top", Part::Bracket, [0.0, 0.0, top], z(), x()),
            face("left", Part::Bracket, [-leg_outer, 0.0, hinge], -x(), z()),
            face("right", Part::Bracket, [leg_outer, 0.0, hinge], x(), z()),
        ],
        panels: vec![],
        joints: vec![JointSpec {
            kind: JointKind::Servo,
            part: Part::Bracket,
            anchor: Point3::new(0.0, 0.0, hinge),
            axis: x(),
            rotation: None,
            lower_limit: -servo::ANGLE_LIMIT,
            upper_limit: servo::ANGLE_LIMIT,
            max_torque: servo::MAX_TORQUE,
            max_speed: servo::MAX_SPEED,
        }],
        inventory: 8,
    }
}

fn solar_module() -> ModuleSpec {
    let plate = solar::PLATE_THICKNESS;
    let [px, py, pz] = solar::PANEL_SIZE;
    let panel_bottom = plate + solar::PANEL_GAP;
    let surface = panel_bottom + pz;
    let lift = surface + solar::RAY_LIFT;
    let [ox, oy] = solar::RAY_OFFSET;
    let mut panel_shape = shape(
        "panel",
        Part::Fixed,
        [0.0, 0.0, panel_bottom + pz / 2.0],
        [px, py, pz],
        0.050,
    );
    panel_shape.is_panel = true;
    ModuleSpec {
        kind: ModuleKind::Solar,
        shapes: vec![
            // Masses (ours) split the 0.066 kg: plate 0.016, panel 0.050.
            shape(
                "plate",
                Part::Fixed,
                [0.0, 0.0, plate / 2.0],
                [FACE, FACE, plate],
                0.016,
            ),
            panel_shape,
        ],
        faces: vec![],
        panels: vec![PanelSpec {
            part: Part::Fixed,
            frame: frame(Point3::new(0.0, 0.0, surface), z(), x()),
            ray_origins: [
                Point3::new(0.0, 0.0, lift),
                Point3::new(ox, oy, lift),
                Point3::new(-ox, oy, lift),
                Point3::new(ox, -oy, lift),
                Point3::new(-ox, -oy, lift),
            ],
        }],
        joints: vec![],
        inventory: 5,
    }
}

/// The flower (docs/model.md §1-2): a hub with five petals round its top,
/// each a solar panel with 5 rays on its own hinge. The sizes, masses and
/// actuator are ours ([`flower`]). In the module frame, petal i hinges on
/// the hub's top edge at radius 27.5 mm in the direction 72°·i. At 0 rad
/// (closed, as developed) it stands upright with its panel facing the
/// flower's axis; at π/2 (open) it lies flat, panel up.
fn flower() -> ModuleSpec {
    let hub_height = flower::HUB_HEIGHT;
    let petal = flower::PETAL_SIZE;
    let mut shapes = vec![shape(
        "hub",
        Part::Fixed,
        [0.0, 0.0, hub_height / 2.0],
        [FACE, FACE, hub_height],
        0.080,
    )];
    let mut panels = Vec::new();
    let mut joints = Vec::new();
    for i in 0..flower::PETALS {
        let part = Part::Petal(i as u8);
        let around = 2.0 * PI * i as f64 / flower::PETALS as f64;
        let radial = Vector3::new(libm::cos(around), libm::sin(around), 0.0);
        // The hinge runs along z × radial, through the middle of the
        // petal's root edge; turning about it by +angle tips the petal
        // from upright (z) to outward (radial).
        let anchor = Point3::new(0.0, 0.0, hub_height) + radial * HALF_FACE;
        joints.push(JointSpec {
            kind: JointKind::Petal(i as u8),
            part,
            anchor,
            axis: z().cross(&radial),
            rotation: Some(crate::geometry::rotation_about(
                &Vector3::z_axis(),
                around + FRAC_PI_2,
            )),
            lower_limit: 0.0,
            upper_limit: flower::OPEN,
            max_torque: flower::ACTUATOR_TORQUE / flower::PETALS as f64,
            max_speed: flower::MAX_SPEED,
        });
        // Closed: the petal's length is up, its panel faces the axis.
        let (length, normal) = (z(), -radial);
        let centre = anchor + length * (petal[0] / 2.0);
        shapes.push(ShapeSpec {
            // Named apart: exports name every box by module and name.
            name: ["petal_0", "petal_1", "petal_2", "petal_3", "petal_4"][i],
            part,
            local: Obb::new(
                frame(centre, normal, length),
                Vector3::new(petal[0] / 2.0, petal[1] / 2.0, petal[2] / 2.0),
            ),
            mass: 0.010,
            is_panel: true,
        });
        let surface = frame(centre + normal * (petal[2] / 2.0), normal, length);
        let lift = solar::RAY_LIFT;
        let at = |u: f64, v: f64| surface * Point3::new(u, v, lift);
        let (ou, ov) = (petal[0] / 2.0 - 0.007, petal[1] / 2.0 - 0.006);
        panels.push(PanelSpec {
            part,
            frame: surface,
            ray_origins: [
                at(0.0, 0.0),
                at(ou, ov),
                at(-ou, ov),
                at(ou, -ov),
                at(-ou, -ov),
            ],
        });
    }
    ModuleSpec {
        kind: ModuleKind::Flower,
        shapes,
        faces: vec![],
        panels,
        joints,
        inventory: 2,
    }
}

static CATALOGUE: LazyLock<[ModuleSpec; 5]> =
    LazyLock::new(|| [base(), cube(), servo_module(), solar_module(), flower()]);

/// The rotation of orientation `k` (0-3): k quarter turns about the face normal.
pub fn orientation_pose(k: u32) -> Pose {
    pose([0.0; 3], z(), FRAC_PI_2 * k as f64)
}

/// Upper bounds on a phenotype's module counts: the lab inventory by
/// default; an experiment may lower any of them (docs/model.md §1, §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Caps {
    pub base: u32,
    pub cube: u32,
    pub servo: u32,
    pub solar: u32,
    pub flower: u32,
    /// Most modules in one robot, base included.
    pub total: u32,
}

impl Default for Caps {
    fn default() -> Self {
        Caps::inventory()
    }
}

/// A cap that asks for more than the lab has, or is otherwise unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CapsError {
    #[error("cap for {kind} is {asked}, but the lab has only {available}")]
    AboveInventory {
        kind: ModuleKind,
        asked: u32,
        available: u32,
    },
    #[error("total cap must be at least 1 (the base)")]
    NoBase,
}

impl Caps {
    /// The lab inventory: 1 base, 1 cube, 8 servos, 5 solar, 2 flowers.
    pub fn inventory() -> Self {
        let of = |k: ModuleKind| k.spec().inventory;
        let caps = Caps {
            base: of(ModuleKind::Base),
            cube: of(ModuleKind::Cube),
            servo: of(ModuleKind::Servo),
            solar: of(ModuleKind::Solar),
            flower: of(ModuleKind::Flower),
            total: 0,
        };
        Caps {
            total: caps.base + caps.cube + caps.servo + caps.solar + caps.flower,
            ..caps
        }
    }

    pub fn of(&self, kind: ModuleKind) -> u32 {
        match kind {
            ModuleKind::Base => self.base,
            ModuleKind::Cube => self.cube,
            ModuleKind::Servo => self.servo,
            ModuleKind::Solar => self.solar,
            ModuleKind::Flower => self.flower,
        }
    }

    /// The inventory with the solar cap lowered to `max_solar`.
    pub fn with_max_solar(max_solar: u32) -> Result<Self, CapsError> {
        let caps = Caps {
            solar: max_solar,
            ..Caps::inventory()
        };
        caps.check()?;
        Ok(caps)
    }

    /// Checks that no cap exceeds the inventory.
    pub fn check(&self) -> Result<(), CapsError> {
        for kind in ModuleKind::ALL {
            let available = kind.spec().inventory;
            if self.of(kind) > available {
                return Err(CapsError::AboveInventory {
                    kind,
                    asked: self.of(kind),
                    available,
                });
            }
        }
        if self.total == 0 || self.base == 0 {
            return Err(CapsError::NoBase);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::CONTACT_TOLERANCE;

    #[test]
    fn masses_match_the_model() {
        assert!((ModuleKind::Cube.spec().mass() - 0.300).abs() < 1e-12);
        assert!((ModuleKind::Servo.spec().mass() - 0.165).abs() < 1e-12);
        assert!((ModuleKind::Solar.spec().mass() - 0.066).abs() < 1e-12);
    }

    #[test]
    fn no_kind_has_more_than_64_faces() {
        // Development keeps a module's occupied faces as bits of a u64.
        for kind in ModuleKind::ALL {
            assert!(kind.female_faces() <= 64, "{kind}");
        }
    }

    #[test]
    fn face_counts_match_the_model() {
        assert_eq!(ModuleKind::Base.female_faces(), 3);
        assert_eq!(ModuleKind::Cube.female_faces(), 5);
        assert_eq!(ModuleKind::Servo.female_faces(), 3);
        assert_eq!(ModuleKind::Solar.female_faces(), 0);
        assert_eq!(ModuleKind::Flower.female_faces(), 0);
        assert_eq!(ModuleKind::Flower.spec().panels.len(), 5);
    }

    #[test]
    fn inventory_caps() {
        let caps = Caps::inventory();
        assert_eq!(
            (
                caps.base,
                caps.cube,
                caps.servo,
                caps.solar,
                caps.flower,
                caps.total
            ),
            (1, 1, 8, 5, 2, 17)
        );
        assert_eq!(Caps::with_max_solar(2).unwrap().solar, 2);
        assert!(matches!(
            Caps::with_max_solar(6),
            Err(CapsError::AboveInventory { .. })
        ));
    }

    #[test]
    fn bracket_clears_the_chassis_over_the_whole_range() {
        let spec = ModuleKind::Servo.spec();
        let joint = spec.joints[0];
        for step in -90..=90 {
            let angle = (step as f64).to_radians();
            let turn = Pose::from_parts(
                nalgebra::Translation3::from(joint.anchor.coords),
                crate::geometry::rotation_about(&nalgebra::Unit::new_normalize(joint.axis), angle),
            ) * Pose::from_parts(
                nalgebra::Translation3::from(-joint.anchor.coords),
                Default::default(),
            );
            for moving in spec.shapes.iter().filter(|s| s.part == Part::Bracket) {
                let moved = moving.local.transformed(&turn);
                for fixed in spec.shapes.iter().filter(|s| s.part == Part::Fixed) {
                    assert!(
                        !moved.overlaps(&fixed.local),
                        "{} hits {} at {step}°",
                        moving.name,
                        fixed.name
                    );
                }
            }
        }
    }

    #[test]
    fn faces_lie_on_their_module_surface() {
        // Each female face centre lies on the boundary of one of its own part's boxes.
        for kind in ModuleKind::ALL {
            let spec = kind.spec();
            for f in &spec.faces {
                let p = Point3::from(f.frame.translation.vector);
                let on_surface = spec.shapes.iter().filter(|s| s.part == f.part).any(|s| {
                    let local = s.local.pose.inverse_transform_point(&p);
                    let h = s.local.half_extents;
                    let inside = (0..3).all(|i| local[i].abs() <= h[i] + CONTACT_TOLERANCE);
                    let on_face =
                        (0..3).any(|i| (local[i].abs() - h[i]).abs() <= CONTACT_TOLERANCE);
                    inside && on_face
                });
                // The base's tilted sites float on struts we do not model.
                if kind != ModuleKind::Base || f.name == "site1" {
                    assert!(on_surface, "{kind} face {} is not on a surface", f.name);
                }
            }
        }
    }
}
