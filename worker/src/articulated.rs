//! A purpose-built reduced-coordinate core for these robots: the dynamics
//! of a fixed-base tree of at most [`MAX_HINGES`] hinges, each segment one
//! rigid body, driven by the servo model and held by its ±90° limits.
//!
//! Written here rather than taken from a crate because no maintained Rust
//! crate offers articulated-body dynamics for small trees without a whole
//! engine around it (rapier's multibodies build dense, heap-allocated
//! matrices every step; that cost is what this core removes).
//!
//! - **Dynamics** in f64 with fixed-size storage (the contact rows' buffers
//!   grow to the robot's count of contact points and are then reused):
//!   forward kinematics, the mass matrix by the composite-rigid-body
//!   algorithm (in spatial form about the world origin), gravity and
//!   Coriolis terms by recursive Newton–Euler, and a
//!   factorisation that follows the tree's sparsity (Featherstone's LTDL),
//!   kept over the substeps while the servos' modes keep their kinds.
//! - **Steps.** The mass matrix and the bias forces are built once per
//!   physics step (`h_outer`, 5 ms by default) and held over
//!   `inner` servo substeps (2 by default, 2.5 ms each), in which the
//!   servo, the stiff part of the motion, is integrated implicitly, and a
//!   saturated servo's angle by the trapezoid of its velocities. A
//!   first-order step of the whole dynamics at 5 ms errs by 7° on a
//!   torque-saturated arm; holding the slowly varying terms and
//!   substepping the servo brings that under 2° (measured with the
//!   Lagrangian model of the tests).
//! - **The servo** is exactly the model's: the torque
//!   τ = clamp(k·(s − θ) + d·(ṡ − θ̇), ±τmax), taken at the end of each
//!   substep (implicit in θ and θ̇), with the clamp solved exactly: each joint
//!   is either tracking (implicit spring), saturated (constant ±τmax, its
//!   angle moving by the mean of its velocities over the substep) or
//!   held at a limit (velocity prescribed), and the set is settled by
//!   iterating the coupled solve until no joint changes.
//! - **Limits** are inelastic stops: a substep that would carry a joint
//!   past ±90° is solved with that joint landing on its limit, as long as
//!   the limit has to push (otherwise the joint is released).
//! - **Same bits everywhere**: trigonometry through `libm`, a fixed
//!   iteration order, no FMA (Rust does not contract `a * b + c`).
//!
//! - **Contacts** in joint space: [`crate::collide`] finds them at every
//!   physics step (the simulator's filtered boxes where the core puts
//!   them); each point becomes the four edges of its friction pyramid
//!   (Jₙ ± μ·Jₜ), soft constraints exactly as MuJoCo makes them (its
//!   default time constant, damping ratio and impedance,
//!   [`CONTACT_SOLREF`], [`CONTACT_SOLIMP`], and its regulariser from the
//!   bodies' mean inverse masses), solved exactly in joint space by
//!   guessing which rows push, as MuJoCo's Newton solver works (each
//!   pushing row a spring added to the system matrix, whose factors are
//!   kept over the substeps), with projected Gauss–Seidel sweeps for the
//!   rare solve whose guesses do not settle. Rigid rows were tried first:
//!   they stuck a pressed segment on the floor by static friction where
//!   MuJoCo and rapier let it slide.
//!
//! [`episode`] scores a robot's episode on the core; it is the simulator's
//! default engine (docs/physics.md has its accuracy against MuJoCo and
//! rapier, and its speed).

use crate::collide::{ContactPoint, Detector, RapierDetector};
use crate::settings::PhysicsSettings;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use pulvinus_common::BodyPlan;
use pulvinus_common::controller::Controller;
use pulvinus_common::light::score_motion;
use pulvinus_common::scenario::{Evaluation, Scenario, Status, Trace};
use std::time::{Duration, Instant};

/// The hinges of the narrow core, for robots without flowers (the lab's 8
/// servos).
pub const MAX_JOINTS: usize = 8;
/// The most hinges a tree may have: 8 servos and 2 flowers' 5 petals. A
/// tree of more than [`MAX_JOINTS`] runs on the core built this wide
/// (every type here takes its width `N`), so robots without flowers keep
/// the narrow core's 8-wide rows.
pub const MAX_HINGES: usize = 18;

/// A joint-space vector (entries past the tree's joints stay 0).
pub type VecN<const N: usize> = SVector<f64, N>;
pub type Vec8 = VecN<MAX_JOINTS>;
type MatN<const N: usize> = SMatrix<f64, N, N>;
#[cfg(test)]
type Mat8 = MatN<MAX_JOINTS>;

const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Why a body plan cannot be simulated by this core.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TreeError {
    #[error("{0} hinges: the articulated core takes at most {MAX_HINGES}")]
    TooManyJoints(usize),
    #[error("segment {0} is not ordered after its parent")]
    Unordered(usize),
}

/// The servo model's parameters for one joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoModel {
    /// k, N·m/rad.
    pub stiffness: f64,
    /// d, N·m·s/rad.
    pub damping: f64,
    /// τmax, N·m.
    pub max_torque: f64,
    /// The motor's back-EMF b, N·m·s/rad: −b·θ̇ on the joint beside the
    /// capped torque.
    pub back_emf: f64,
    /// Limits, rad.
    pub lower: f64,
    pub upper: f64,
}

impl ServoModel {
    /// Servo `j` of `plan` under `settings`' gains.
    pub fn of(plan: &BodyPlan, j: usize, settings: &PhysicsSettings) -> ServoModel {
        let joint = &plan.joints[j];
        let share = joint.torque_share();
        ServoModel {
            stiffness: settings.stiffness as f64 * share,
            damping: settings.damping as f64 * share,
            max_torque: joint.max_torque,
            back_emf: joint.back_emf(),
            lower: joint.lower_limit,
            upper: joint.upper_limit,
        }
    }
}

/// `frame` turned by `angle` about its x axis (frame · Rx(angle)), its
/// columns worked out alone: x stays, y and z turn in their plane. The
/// angle's sine and cosine are libm's `sincos` (one argument reduction for
/// both, the same bits as `sin` and `cos` apart, tested).
fn turned_about_x(frame: &Matrix3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = libm::sincos(angle);
    let (y, z) = (frame.column(1), frame.column(2));
    Matrix3::from_columns(&[frame.column(0).into_owned(), y * c + z * s, z * c - y * s])
}

/// The tree: constant data of the robot.
#[derive(Clone, Debug)]
pub struct Tree<const N: usize = MAX_JOINTS> {
    n: usize,
    /// The parent joint of each joint's body (None: hangs on the base).
    parent: [Option<usize>; N],
    /// The body frame at zero angle in its parent's frame (or the world
    /// for a body on the base): rotation and origin (the hinge).
    rest_rotation: [Matrix3<f64>; N],
    rest_origin: [Vector3<f64>; N],
    mass: [f64; N],
    /// Centre of mass and inertia about it, body frame.
    centre: [Vector3<f64>; N],
    inertia: [Matrix3<f64>; N],
    servo: [ServoModel; N],
    /// Each body's mean translational inverse mass at zero angles (the
    /// trace of J·M⁻¹·Jᵀ at its centre of mass, over 3): MuJoCo's
    /// `body_invweight0`, which scales its contacts' softness.
    invweight: [f64; N],
}

/// Where every body is, world frame.
#[derive(Clone, Copy, Debug)]
pub struct Kinematics<const N: usize = MAX_JOINTS> {
    pub rotation: [Matrix3<f64>; N],
    /// The hinge point (body frame origin).
    pub origin: [Vector3<f64>; N],
    /// The hinge axis.
    pub axis: [Vector3<f64>; N],
    pub centre: [Vector3<f64>; N],
    /// Angular velocity, and the velocity of the centre of mass.
    pub angular_velocity: [Vector3<f64>; N],
    pub velocity: [Vector3<f64>; N],
    /// The inertia about the centre of mass in world axes (R·I·Rᵀ), for
    /// the mass matrix and the bias alike.
    pub inertia: [Matrix3<f64>; N],
}

impl<const N: usize> Kinematics<N> {
    /// Every body at the origin, unturned and at rest, before the tree's
    /// joints are written in.
    pub fn unset() -> Kinematics<N> {
        Kinematics {
            rotation: [Matrix3::identity(); N],
            origin: [Vector3::zeros(); N],
            axis: [Vector3::zeros(); N],
            centre: [Vector3::zeros(); N],
            angular_velocity: [Vector3::zeros(); N],
            velocity: [Vector3::zeros(); N],
            inertia: [Matrix3::zeros(); N],
        }
    }
}

/// The state that moves: joint angles and velocities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State<const N: usize = MAX_JOINTS> {
    pub angle: VecN<N>,
    pub velocity: VecN<N>,
}

impl<const N: usize> Tree<N> {
    /// The tree of a body plan: body j is the segment that servo j turns.
    /// Long because it gathers, once per robot, every constant the step
    /// reads (each body's inertia, joint axis and offsets, the servo
    /// models), checking the plan's tree on the way.
    pub fn new(plan: &BodyPlan, servo: impl Fn(usize) -> ServoModel) -> Result<Tree<N>, TreeError> {
        let n = plan.joints.len();
        if n > N {
            return Err(TreeError::TooManyJoints(n));
        }
        let mut tree = Tree {
            n,
            parent: [None; N],
            rest_rotation: [Matrix3::identity(); N],
            rest_origin: [Vector3::zeros(); N],
            mass: [0.0; N],
            centre: [Vector3::zeros(); N],
            inertia: [Matrix3::zeros(); N],
            servo: [ServoModel {
                stiffness: 0.0,
                damping: 0.0,
                max_torque: 0.0,
                back_emf: 0.0,
                lower: 0.0,
                upper: 0.0,
            }; N],
            invweight: [0.0; N],
        };
        for (j, joint) in plan.joints.iter().enumerate() {
            let segment = &plan.segments[joint.child_segment];
            let parent_segment = &plan.segments[joint.parent_segment];
            tree.parent[j] = parent_segment.joint;
            if let Some(p) = parent_segment.joint
                && p >= j
            {
                return Err(TreeError::Unordered(joint.child_segment));
            }
            let rest = parent_segment.frame.inverse() * segment.frame;
            tree.rest_rotation[j] = rest.rotation.to_rotation_matrix().into_inner();
            tree.rest_origin[j] = rest.translation.vector;
            // Mass properties of the segment's boxes, in its frame.
            let to_body = segment.frame.inverse();
            let shapes: Vec<_> = plan
                .shapes
                .iter()
                .filter(|x| x.segment == joint.child_segment)
                .collect();
            let mass: f64 = shapes.iter().map(|x| x.mass).sum();
            let centre = if mass > 0.0 {
                shapes
                    .iter()
                    .map(|x| (to_body * x.obb.pose).translation.vector * x.mass)
                    .sum::<Vector3<f64>>()
                    / mass
            } else {
                Vector3::zeros()
            };
            let mut inertia = Matrix3::zeros();
            for x in &shapes {
                let (h, m) = (x.obb.half_extents, x.mass);
                let own = Matrix3::from_diagonal(&Vector3::new(
                    m / 3.0 * (h.y * h.y + h.z * h.z),
                    m / 3.0 * (h.x * h.x + h.z * h.z),
                    m / 3.0 * (h.x * h.x + h.y * h.y),
                ));
                let pose = to_body * x.obb.pose;
                let r = pose.rotation.to_rotation_matrix().into_inner();
                let d = pose.translation.vector - centre;
                inertia += r * own * r.transpose()
                    + (Matrix3::identity() * d.dot(&d) - d * d.transpose()) * m;
            }
            tree.mass[j] = mass;
            tree.centre[j] = centre;
            tree.inertia[j] = inertia;
            tree.servo[j] = servo(j);
        }
        let rest = State {
            angle: VecN::<N>::zeros(),
            velocity: VecN::<N>::zeros(),
        };
        let k = tree.kinematics(&rest);
        let mut mass = tree.mass_matrix(&k);
        for j in n..N {
            mass[(j, j)] = 1.0;
        }
        if let Some(factor) = mass.cholesky() {
            for j in 0..n {
                let rows = tree.point_jacobians(
                    &k,
                    Some(j),
                    &k.centre[j],
                    &[Vector3::x(), Vector3::y(), Vector3::z()],
                );
                tree.invweight[j] = rows
                    .iter()
                    .map(|row| row.dot(&factor.solve(row)))
                    .sum::<f64>()
                    / 3.0;
            }
        }
        Ok(tree)
    }

    pub fn joints(&self) -> usize {
        self.n
    }

    /// The joint-space rows of the velocity of the point `p` (world)
    /// carried by the body of `joint` (None: the base, which does not
    /// move), along each of three `directions`: the path to the root is
    /// walked once, each joint's axis × (p − hinge) worked out once and
    /// dotted with each direction (a contact point's normal and tangents
    /// are found every step for every point).
    fn point_jacobians(
        &self,
        k: &Kinematics<N>,
        joint: Option<usize>,
        p: &Vector3<f64>,
        directions: &[Vector3<f64>; 3],
    ) -> [VecN<N>; 3] {
        let mut rows = [VecN::<N>::zeros(); 3];
        let mut j = joint;
        while let Some(i) = j {
            let moment = k.axis[i].cross(&(p - k.origin[i]));
            for (row, direction) in rows.iter_mut().zip(directions) {
                row[i] = direction.dot(&moment);
            }
            j = self.parent[i];
        }
        rows
    }

    /// Joint accelerations under joint torques `torque` in `state`
    /// (unused entries past the tree's joints are 0).
    pub fn acceleration(&self, state: &State<N>, torque: &VecN<N>) -> VecN<N> {
        let k = self.kinematics(state);
        let mass = self.mass_matrix(&k);
        let rhs = torque - self.bias(&k, state);
        match mass.cholesky() {
            Some(c) => c.solve(&rhs),
            None => VecN::<N>::from_element(f64::NAN),
        }
    }

    /// Poses and velocities of every body for `state` (the base frame is
    /// the world's).
    pub fn kinematics(&self, state: &State<N>) -> Kinematics<N> {
        let mut k = Kinematics::unset();
        self.kinematics_into(state, &mut k);
        k
    }

    /// [`Tree::kinematics`] written into `k` (the episode keeps one and
    /// overwrites the tree's joints in it every step: a `Kinematics` is
    /// some 2 KB, and building and returning it anew was a tenth of a
    /// contact-bound evaluation in copies). Entries past the tree's joints
    /// are left as they are.
    pub fn kinematics_into(&self, state: &State<N>, k: &mut Kinematics<N>) {
        for j in 0..self.n {
            let (parent_rotation, parent_origin, parent_omega, parent_centre, parent_velocity) =
                match self.parent[j] {
                    Some(p) => (
                        k.rotation[p],
                        k.origin[p],
                        k.angular_velocity[p],
                        k.centre[p],
                        k.velocity[p],
                    ),
                    None => (
                        Matrix3::identity(),
                        Vector3::zeros(),
                        Vector3::zeros(),
                        Vector3::zeros(),
                        Vector3::zeros(),
                    ),
                };
            let frame = parent_rotation * self.rest_rotation[j];
            k.axis[j] = frame.column(0).into_owned();
            k.rotation[j] = turned_about_x(&frame, state.angle[j]);
            k.origin[j] = parent_origin + parent_rotation * self.rest_origin[j];
            k.centre[j] = k.origin[j] + k.rotation[j] * self.centre[j];
            k.inertia[j] = k.rotation[j] * self.inertia[j] * k.rotation[j].transpose();
            k.angular_velocity[j] = parent_omega + k.axis[j] * state.velocity[j];
            // The hinge moves with the parent; the centre turns about it.
            let hinge_velocity =
                parent_velocity + parent_omega.cross(&(k.origin[j] - parent_centre));
            k.velocity[j] =
                hinge_velocity + k.angular_velocity[j].cross(&(k.centre[j] - k.origin[j]));
        }
    }

    /// The joint-space mass matrix (composite-rigid-body algorithm, in
    /// spatial form about the world origin). Each subtree's composite is
    /// its mass m, first moment h = Σ m·c and inertia J about the origin.
    /// A unit acceleration of hinge i (axis a through o) is the motion
    /// (ω = a, v = o × a) at the origin; the subtree's momentum rate is
    /// then (J·a + h × v, m·v + a × h), and column i of the matrix is the
    /// power of that wrench on each ancestor's motion (its own entry
    /// included): a·n + (o × a)·f. No inertia is shifted to a centre of
    /// mass or a hinge (half the arithmetic of shifting each subtree's
    /// twice, which it replaced).
    fn mass_matrix(&self, k: &Kinematics<N>) -> MatN<N> {
        let mut mass = [0.0; N];
        let mut moment = [Vector3::zeros(); N];
        let mut inertia = [Matrix3::zeros(); N];
        // Each hinge's motion at the origin: o × a.
        let mut sweep = [Vector3::zeros(); N];
        for j in 0..self.n {
            let (m, c) = (self.mass[j], k.centre[j]);
            mass[j] = m;
            moment[j] = c * m;
            // The body's inertia about the origin (parallel axes).
            let cc = c.dot(&c);
            inertia[j] = k.inertia[j]
                + Matrix3::new(
                    cc - c.x * c.x,
                    -c.x * c.y,
                    -c.x * c.z,
                    -c.y * c.x,
                    cc - c.y * c.y,
                    -c.y * c.z,
                    -c.z * c.x,
                    -c.z * c.y,
                    cc - c.z * c.z,
                ) * m;
            sweep[j] = k.origin[j].cross(&k.axis[j]);
        }
        // The composites, summed leaf to root.
        for j in (0..self.n).rev() {
            if let Some(p) = self.parent[j] {
                mass[p] += mass[j];
                let (h, i) = (moment[j], inertia[j]);
                moment[p] += h;
                inertia[p] += i;
            }
        }
        let mut m = MatN::<N>::zeros();
        for i in 0..self.n {
            let (a, v, h) = (k.axis[i], sweep[i], moment[i]);
            let torque = inertia[i] * a + h.cross(&v);
            let force = v * mass[i] + a.cross(&h);
            m[(i, i)] = a.dot(&torque) + v.dot(&force);
            let mut j = self.parent[i];
            while let Some(p) = j {
                let value = k.axis[p].dot(&torque) + sweep[p].dot(&force);
                m[(p, i)] = value;
                m[(i, p)] = value;
                j = self.parent[p];
            }
        }
        for i in self.n..N {
            m[(i, i)] = 1.0;
        }
        m
    }

    /// Joint torques that give zero joint acceleration: gravity, Coriolis
    /// and centrifugal terms (recursive Newton–Euler).
    fn bias(&self, k: &Kinematics<N>, state: &State<N>) -> VecN<N> {
        let mut alpha = [Vector3::zeros(); N];
        let mut accel = [Vector3::zeros(); N];
        let mut force = [Vector3::zeros(); N];
        let mut moment = [Vector3::zeros(); N];
        for j in 0..self.n {
            let omega = k.angular_velocity[j];
            let (parent_alpha, parent_omega, parent_accel, parent_centre) = match self.parent[j] {
                Some(p) => (alpha[p], k.angular_velocity[p], accel[p], k.centre[p]),
                None => (
                    Vector3::zeros(),
                    Vector3::zeros(),
                    Vector3::zeros(),
                    Vector3::zeros(),
                ),
            };
            // With zero joint acceleration: the axis turns with the parent.
            alpha[j] = parent_alpha + parent_omega.cross(&(k.axis[j] * state.velocity[j]));
            let to_hinge = k.origin[j] - parent_centre;
            let hinge_accel = parent_accel
                + parent_alpha.cross(&to_hinge)
                + parent_omega.cross(&parent_omega.cross(&to_hinge));
            let arm = k.centre[j] - k.origin[j];
            accel[j] = hinge_accel + alpha[j].cross(&arm) + omega.cross(&omega.cross(&arm));
            let inertia = k.inertia[j];
            force[j] = (accel[j] - GRAVITY) * self.mass[j];
            // Moment about the hinge point.
            moment[j] = inertia * alpha[j] + omega.cross(&(inertia * omega)) + arm.cross(&force[j]);
        }
        let mut tau = VecN::<N>::zeros();
        for j in (0..self.n).rev() {
            tau[j] = k.axis[j].dot(&moment[j]);
            if let Some(p) = self.parent[j] {
                let (f, m) = (force[j], moment[j]);
                force[p] += f;
                moment[p] += m + (k.origin[j] - k.origin[p]).cross(&f);
            }
        }
        tau
    }
}

/// How a joint is solved in a substep.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    /// The servo tracks: implicit spring and damper.
    Tracking,
    /// The servo pushes with this constant torque (±τmax).
    Saturated(f64),
    /// Held on this limit (its velocity is prescribed).
    AtLimit(f64),
}

/// What each joint's mode makes of the system matrix: a tracking servo
/// adds its implicit spring to the diagonal, a joint at a limit is pinned,
/// a saturated one adds nothing. Two sets of modes of the same kinds share
/// one factorisation.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Kinds<const N: usize> {
    tracking: [bool; N],
    pinned: [bool; N],
}

impl<const N: usize> Kinds<N> {
    /// The kinds of `modes`; the unused joints past `n` are pinned at 0.
    fn of(modes: &[Mode; N], n: usize) -> Kinds<N> {
        let mut kinds = Kinds {
            tracking: [false; N],
            pinned: [true; N],
        };
        for (j, mode) in modes.iter().enumerate().take(n) {
            kinds.tracking[j] = *mode == Mode::Tracking;
            kinds.pinned[j] = matches!(mode, Mode::AtLimit(_));
        }
        kinds
    }
}

/// The core: a tree and its state.
#[derive(Clone, Debug)]
pub struct Articulated<const N: usize = MAX_JOINTS> {
    pub tree: Tree<N>,
    pub state: State<N>,
    /// Servo torques applied in the last substep, N·m.
    pub torque: VecN<N>,
    /// How each joint was solved in the last substep.
    modes: [Mode; N],
    /// The system matrix (the mass matrix with the servos' implicit terms)
    /// and its factors, refactored in place when the modes' kinds change.
    system: Reduced<N>,
    /// The contact rows' buffers, reused from step to step.
    rows: ContactRows<N>,
    /// Whether to time the contact solve, and its time so far.
    timed: bool,
    contact_time: Duration,
}

impl<const N: usize> Articulated<N> {
    pub fn new(tree: Tree<N>) -> Articulated<N> {
        Articulated {
            tree,
            state: State {
                angle: VecN::<N>::zeros(),
                velocity: VecN::<N>::zeros(),
            },
            torque: VecN::<N>::zeros(),
            modes: [Mode::Tracking; N],
            system: Reduced::default(),
            rows: ContactRows::default(),
            timed: false,
            contact_time: Duration::ZERO,
        }
    }

    /// Advances by `inner` substeps of `h` seconds, the mass matrix and
    /// bias held from the start. `setpoint[j]` is servo j's setpoint at the
    /// start, `slew[j]` its rate (rad/s) over the whole step. `contacts` are
    /// the contact points found at the start (their gaps are carried along
    /// the substeps), with friction coefficient `friction` (a pyramid).
    pub fn step(
        &mut self,
        h: f64,
        inner: usize,
        setpoint: &[f64],
        slew: &[f64],
        contacts: &mut [Contact<N>],
        friction: f64,
    ) {
        let k = self.tree.kinematics(&self.state);
        self.step_from(&k, h, inner, setpoint, slew, contacts, friction);
    }

    /// [`Articulated::step`] with the kinematics of the current state
    /// already at hand (the episode finds the contacts with them).
    ///
    /// Long on purpose: it is the core's inner loop, a servo substep at a
    /// time (setpoints, the servo and limit modes, the joint-space solve
    /// with contacts, the modes settled, the integration), over fixed-size
    /// state its stages share and reuse across substeps (the factors held
    /// while the modes keep their kinds); split, that state would be
    /// passed around by the dozen.
    #[allow(clippy::too_many_arguments)]
    fn step_from(
        &mut self,
        k: &Kinematics<N>,
        h: f64,
        inner: usize,
        setpoint: &[f64],
        slew: &[f64],
        contacts: &mut [Contact<N>],
        friction: f64,
    ) {
        let n = self.tree.n;
        let mass = self.tree.mass_matrix(k);
        let bias = self.tree.bias(k, &self.state);
        // The system matrix's factors and the contact rows' responses, kept
        // while the servo and limit modes keep their kinds (the matrix is
        // then the same: the mass matrix is held over the step).
        let mut factored = false;
        self.rows.reset(contacts.len());
        // Each substep starts from the modes the last one settled on (they
        // seldom change).
        let mut modes = self.modes;
        for sub in 0..inner {
            let q = self.state.angle;
            let v0 = self.state.velocity;
            // The setpoints at the end of this substep.
            let target: [f64; N] = std::array::from_fn(|j| {
                if j < n {
                    setpoint[j] + slew[j] * h * (sub + 1) as f64
                } else {
                    0.0
                }
            });
            let momentum = mass * v0 - bias * h;
            let mut velocity = v0;
            // The modes the last solve was made under: if the iterations run
            // out before the modes settle, the motion keeps to those.
            let mut solved = modes;
            for _ in 0..4 * N {
                solved = modes;
                let kinds = Kinds::of(&modes, n);
                if !factored || self.system.kinds != kinds {
                    let a = &mut self.system.a;
                    *a = mass;
                    for j in 0..n {
                        let s = &self.tree.servo[j];
                        // The back-EMF in every mode, implicit as the
                        // tracking servo's spring and damper are.
                        a[(j, j)] += h * s.back_emf;
                        if modes[j] == Mode::Tracking {
                            a[(j, j)] += h * (h * s.stiffness + s.damping);
                        }
                    }
                    // Factored only if a solve needs it: with contacts the
                    // joint-space solve factors the matrix with its
                    // springs instead, and mostly needs nothing else.
                    self.system.defer(kinds, n, &self.tree.parent);
                    factored = true;
                    self.rows.invalidate();
                }
                let mut rhs = momentum;
                for j in 0..n {
                    let s = &self.tree.servo[j];
                    match modes[j] {
                        Mode::Tracking => {
                            rhs[j] += h * (s.stiffness * (target[j] - q[j]) + s.damping * slew[j]);
                        }
                        Mode::Saturated(t) => rhs[j] += h * t,
                        Mode::AtLimit(limit) => velocity[j] = (limit - q[j]) / h,
                    }
                }
                for j in n..N {
                    velocity[j] = 0.0;
                }
                let contact_impulse = if contacts.is_empty() {
                    velocity = self.system.factored().solve(&rhs, &velocity);
                    VecN::<N>::zeros()
                } else {
                    // The velocities without contacts are solved for there,
                    // if they are needed.
                    let clock = now(self.timed);
                    let impulse = solve_contacts(
                        &mut self.rows,
                        &mut self.system,
                        &rhs,
                        h,
                        &v0,
                        &mut velocity,
                        contacts,
                        friction,
                    );
                    lap(clock, &mut self.contact_time);
                    impulse
                };
                // The joint torques the solution implies (contacts apart):
                // only a joint at a limit needs them.
                let implied = kinds
                    .pinned
                    .iter()
                    .take(n)
                    .any(|&p| p)
                    .then(|| (mass * velocity - momentum - contact_impulse) / h);
                let mut changed = false;
                for j in 0..n {
                    let s = &self.tree.servo[j];
                    let spring = s.stiffness * (target[j] - q[j] - h * velocity[j])
                        + s.damping * (slew[j] - velocity[j]);
                    let next = q[j] + h * displacement_rate(modes[j], v0[j], velocity[j]);
                    let mode = match modes[j] {
                        Mode::Tracking | Mode::Saturated(_) if next > s.upper => {
                            Mode::AtLimit(s.upper)
                        }
                        Mode::Tracking | Mode::Saturated(_) if next < s.lower => {
                            Mode::AtLimit(s.lower)
                        }
                        Mode::Tracking if spring.abs() > s.max_torque => {
                            Mode::Saturated(spring.clamp(-s.max_torque, s.max_torque))
                        }
                        Mode::Saturated(t) if spring.abs() <= s.max_torque || spring * t < 0.0 => {
                            Mode::Tracking
                        }
                        Mode::AtLimit(limit) => {
                            // The servo's torque plus the limit's must hold the
                            // joint; the limit can only push away from itself.
                            let servo = spring.clamp(-s.max_torque, s.max_torque)
                                - s.back_emf * velocity[j];
                            let stop = implied.as_ref().map_or(0.0, |t| t[j]) - servo;
                            let pushes = if limit == s.upper {
                                stop <= 0.0
                            } else {
                                stop >= 0.0
                            };
                            if pushes { modes[j] } else { Mode::Tracking }
                        }
                        m => m,
                    };
                    if mode != modes[j] {
                        modes[j] = mode;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            modes = solved;
            for j in 0..n {
                let s = &self.tree.servo[j];
                self.torque[j] = match modes[j] {
                    Mode::Saturated(t) => t,
                    _ => (s.stiffness * (target[j] - q[j] - h * velocity[j])
                        + s.damping * (slew[j] - velocity[j]))
                        .clamp(-s.max_torque, s.max_torque),
                } - s.back_emf * velocity[j];
            }
            let mut rate = velocity;
            for j in 0..n {
                rate[j] = displacement_rate(modes[j], v0[j], velocity[j]);
                self.state.angle[j] = q[j] + h * rate[j];
            }
            self.state.velocity = velocity;
            for c in contacts.iter_mut() {
                c.gap += h * c.normal.dot(&rate);
            }
        }
        self.modes = modes;
    }
}

/// How fast a joint's angle moves over a substep in which its velocity
/// goes from `start` to `end`, by its mode: a saturated servo's torque is
/// constant over the substep, so its angle follows the trapezoid of the
/// two velocities (exact for a constant acceleration); a tracking servo's
/// is implicit (backward Euler, `end`, which its spring and damper are
/// solved with), and a joint at a limit lands on it at `end`.
///
/// The trapezoid halves the saturated arm's error against the Lagrangian
/// reference at every substep count (docs/physics.md), so 2 substeps a
/// physics step err less than 5 did with backward Euler throughout.
#[inline]
fn displacement_rate(mode: Mode, start: f64, end: f64) -> f64 {
    match mode {
        Mode::Saturated(_) => 0.5 * (start + end),
        Mode::Tracking | Mode::AtLimit(_) => end,
    }
}

/// One contact point between a robot segment and the floor, an obstacle
/// or another segment, as joint-space rows: the relative velocity along
/// the normal (positive: separating) and along two tangents is
/// `normal · q̇`, `tangent[i] · q̇`.
#[derive(Clone, Copy, Debug)]
pub struct Contact<const N: usize = MAX_JOINTS> {
    pub normal: VecN<N>,
    pub tangent: [VecN<N>; 2],
    /// Signed distance, m (negative: penetrating), carried over substeps.
    pub gap: f64,
    /// Impulses of the last substep (the friction pyramid's edges), to
    /// start from.
    pub impulse: [f64; EDGES],
    /// Which point this is ([`ContactPoint`]'s key: the pair and its
    /// features), to carry its impulses over to the next physics step.
    pub key: [u32; 4],
    /// The two sides' mean inverse masses ([`Tree`]'s `invweight`), 1/kg.
    weight: f64,
    /// Whether one side is the world or the base (the floor, an
    /// obstacle): the rows then move only joints on the other side's path
    /// from the root.
    one_body: bool,
}

/// The contacts' softness as MuJoCo's `solref` (time constant, s; damping
/// ratio) and `solimp` (impedance at no penetration, at `width` metres and
/// beyond, the sigmoid's midpoint; its power is 2). The MJCF export writes
/// the same figures, so the core and its MuJoCo reference share one
/// contact model. Soft rows are what make a pressed contact's forces
/// definite: a segment held by its hinge and pressed on the floor is
/// statically indeterminate, and rigid rows settle on whatever split the
/// solver reached first (docs/physics.md).
///
/// `solimp` is MuJoCo's default. The time constant is a quarter of
/// MuJoCo's default 0.02 s, twice the core's 2.5 ms servo substep (the
/// shortest MuJoCo's soft rows stay stable at): the robot's parts are
/// 3 mm plates, brackets and 6 mm panels pushed by 1.5 N·m servos, which
/// at 0.02 s sank several millimetres into each other and went through
/// (docs/physics.md, *Self-collision*); at 0.005 s a stalled servo holds
/// them a few tenths of a millimetre apart.
pub const CONTACT_SOLREF: [f64; 2] = [0.005, 1.0];
pub const CONTACT_SOLIMP: [f64; 4] = [0.9, 0.95, 0.001, 0.5];
/// Projected Gauss–Seidel sweeps over the contact rows per solve, at most;
/// they stop once a sweep changes no impulse by more than this share of
/// the largest.
const CONTACT_SWEEPS: usize = 16;
const CONTACT_TOLERANCE: f64 = 1e-3;

/// MuJoCo's impedance d ∈ (0, 1) of a contact `penetration` metres deep.
fn impedance(penetration: f64) -> f64 {
    let [low, high, width, mid] = CONTACT_SOLIMP;
    let x = (penetration / width).clamp(0.0, 1.0);
    let y = if x <= mid {
        x * x / mid
    } else {
        1.0 - (1.0 - x) * (1.0 - x) / (1.0 - mid)
    };
    low + y * (high - low)
}

/// The contact rows of one physics step with their responses under one
/// system matrix: the joint-velocity change per unit impulse of each row,
/// and each row's own effective inverse mass J·A⁻¹·Jᵀ. The rows of a
/// point are the four edges of its friction pyramid, J = Jₙ ± μ·Jₜᵢ, as
/// MuJoCo's pyramidal cones (the default of its MJCF). A point's rows are
/// worked out the first time it touches in a step (most points found by
/// the prediction distance never do), and their responses only if the
/// sweeps need them, once per system matrix. The
/// buffers are kept from step to step: nothing is allocated once they have
/// grown to the robot's count of contact points.
#[derive(Clone, Debug, Default)]
struct ContactRows<const N: usize> {
    jacobian: Vec<VecN<N>>,
    response: Vec<VecN<N>>,
    diagonal: Vec<f64>,
    /// Whether point i's rows are worked out under the current matrix.
    ready: Vec<bool>,
    /// The solve's rows (those of the touching points, in sweep order):
    /// their index, and each row's coupling with the row swept before it.
    active: Vec<ActiveRow>,
    /// Whether point i's rows move only joints on one path from the root
    /// (each an ancestor of the next), so that adding them to the system
    /// matrix keeps its tree sparsity ([`solve_in_joint_space`]).
    on_a_path: Vec<bool>,
    /// Whether each touching row is in the guessed set of pushing rows.
    pushing: Vec<bool>,
    /// How far each touching row's velocity falls short of its target
    /// under the last guess's solution (a pushing row's impulse is that
    /// over its regulariser).
    shortfall: Vec<f64>,
    /// Whether point i's rows are worked out this step.
    shaped: Vec<bool>,
    /// The system matrix with the pushing rows' springs added, factored:
    /// kept while they push, their springs stay near those factored and
    /// the system matrix stays (the rows are held over the step's
    /// substeps).
    springs: Reduced<N>,
    /// Whether `springs` holds the factors of the current guess's matrix.
    springs_factored: bool,
    /// The rows `springs` was made with (indices in `jacobian`) and their
    /// springs 1/R in it.
    springs_of: Vec<(usize, f64)>,
    /// The pushing rows of the current guess (positions in `active`).
    pushed: Vec<usize>,
    /// Contact solves made, and those left to the sweeps.
    solves: u64,
    swept: u64,
}

/// A row of one contact solve.
#[derive(Clone, Copy, Debug, Default)]
struct ActiveRow {
    /// Its index in [`ContactRows`]' rows.
    row: usize,
    /// Its target velocity, regulariser and gain (1 / (its effective
    /// inverse mass + its regulariser)).
    target: f64,
    regulariser: f64,
    gain: f64,
    /// J·A⁻¹·Jᵀ between it and the row swept before it (the last row, for
    /// the first: how much that row's impulse moves this row's velocity),
    /// times its gain.
    coupling: f64,
}

/// Rows per contact point: the pyramid's edges.
const EDGES: usize = 4;

impl<const N: usize> ContactRows<N> {
    /// Room for `points` contact points, none worked out.
    fn reset(&mut self, points: usize) {
        self.jacobian.resize(EDGES * points, VecN::<N>::zeros());
        self.response.resize(EDGES * points, VecN::<N>::zeros());
        self.diagonal.resize(EDGES * points, 0.0);
        self.ready.clear();
        self.ready.resize(points, false);
        self.on_a_path.resize(points, false);
        self.shaped.clear();
        self.shaped.resize(points, false);
        self.springs_factored = false;
    }

    /// The system matrix changed: every point's responses are stale.
    fn invalidate(&mut self) {
        self.ready.iter_mut().for_each(|r| *r = false);
        self.springs_factored = false;
    }

    /// Works out point `i`'s rows (its pyramid's edges), and whether they
    /// keep to one path from the root of the tree of `parent`.
    fn shape(&mut self, i: usize, c: &Contact<N>, friction: f64, parent: &[Option<usize>; N]) {
        for t in 0..2 {
            let row = c.tangent[t] * friction;
            let r = EDGES * i + 2 * t;
            self.jacobian[r] = c.normal + row;
            self.jacobian[r + 1] = c.normal - row;
        }
        // The joints the point's rows move lie on one path from the root
        // if walking up from the deepest of them (joints are numbered
        // after their parents) meets them all; they do if the point moves
        // one body only (they are among its ancestors).
        self.on_a_path[i] = c.one_body || {
            let moves =
                |j: usize| c.normal[j] != 0.0 || c.tangent[0][j] != 0.0 || c.tangent[1][j] != 0.0;
            let moved = (0..N).filter(|&j| moves(j)).count();
            let mut met = 0;
            let mut joint = (0..N).rev().find(|&j| moves(j));
            while let Some(j) = joint {
                met += usize::from(moves(j));
                joint = parent[j];
            }
            met == moved
        };
        self.shaped[i] = true;
    }

    /// Works out point `i`'s rows' responses under `system` (for the
    /// sweeps).
    fn prepare(&mut self, i: usize, c: &Contact<N>, system: &Reduced<N>, friction: f64) {
        let normal = system.response(&c.normal);
        for t in 0..2 {
            let tangent = system.response(&c.tangent[t]) * friction;
            let r = EDGES * i + 2 * t;
            self.response[r] = normal + tangent;
            self.response[r + 1] = normal - tangent;
        }
        for r in EDGES * i..EDGES * (i + 1) {
            self.diagonal[r] = self.jacobian[r].dot(&self.response[r]);
        }
        self.ready[i] = true;
    }
}

/// Solves the contact impulses for one substep (the servo and limit modes
/// held), exactly in joint space ([`solve_in_joint_space`]) or, when that
/// does not settle, by projected Gauss–Seidel on the joint velocities
/// (each row's impulse change moves them by its response) from the last
/// substep's impulses, and returns the joint impulse the contacts apply.
/// `rhs` is the substep's right-hand side without contacts, and
/// `velocity` holds the pinned joints' velocities on entry (the rest are
/// solved for).
///
/// Each row (an edge of a point's friction pyramid) is MuJoCo's soft
/// constraint in impulse form: with the row's velocity u₀ at the
/// substep's start (`start`), its reference acceleration a = −b·u₀ − k·r
/// (r the point's gap), and regulariser R, the impulse λ ≥ 0 satisfies
/// u(λ) + R·λ = u₀ + h·a. b, k and the impedance d come from
/// [`CONTACT_SOLREF`] and [`CONTACT_SOLIMP`] as MuJoCo computes them, and
/// R = (1 − d)/d · (1 + μ²)/2 · (w₁ + w₂), w the two sides' mean inverse
/// masses ([`Tree`]'s `invweight`), as MuJoCo's for pyramid edges. A point
/// not yet touching (r > 0) pushes nothing.
#[allow(clippy::too_many_arguments)]
fn solve_contacts<const N: usize>(
    rows: &mut ContactRows<N>,
    system: &mut Reduced<N>,
    rhs: &VecN<N>,
    h: f64,
    start: &VecN<N>,
    velocity: &mut VecN<N>,
    contacts: &mut [Contact<N>],
    friction: f64,
) -> VecN<N> {
    let [timeconst, dampratio] = CONTACT_SOLREF;
    let high = CONTACT_SOLIMP[1];
    let damping = 2.0 / (high * timeconst);
    rows.active.clear();
    for (i, c) in contacts.iter_mut().enumerate() {
        if c.gap > 0.0 {
            c.impulse = [0.0; EDGES];
            continue;
        }
        if !rows.shaped[i] {
            rows.shape(i, c, friction, &system.parent);
        }
        let d = impedance(-c.gap);
        let stiffness = d / (high * high * timeconst * timeconst * dampratio * dampratio);
        let regulariser = (1.0 - d) / d * (1.0 + friction * friction) / 2.0 * c.weight;
        for e in 0..EDGES {
            let r = EDGES * i + e;
            let u0 = rows.jacobian[r].dot(start);
            rows.active.push(ActiveRow {
                row: r,
                target: u0 - h * (damping * u0 + stiffness * c.gap),
                regulariser,
                gain: 0.0,
                coupling: 0.0,
            });
        }
    }
    if rows.active.is_empty() {
        *velocity = system.factored().solve(rhs, velocity);
        return VecN::<N>::zeros();
    }
    rows.solves += 1;
    if let Some(impulse) = solve_in_joint_space(rows, system, rhs, velocity, contacts) {
        return impulse;
    }
    rows.swept += 1;
    let system = system.factored();
    *velocity = system.solve(rhs, velocity);
    for a in 0..rows.active.len() {
        let row = rows.active[a];
        let i = row.row / EDGES;
        if !rows.ready[i] {
            rows.prepare(i, &contacts[i], system, friction);
        }
        let inverse = rows.diagonal[row.row] + row.regulariser;
        rows.active[a].gain = if inverse > 0.0 { 1.0 / inverse } else { 0.0 };
        // Start from the last substep's impulses.
        let lambda = contacts[i].impulse[row.row % EDGES];
        *velocity += rows.response[row.row] * lambda;
    }
    let (jacobian, response, active) = (&rows.jacobian, &rows.response, &mut rows.active);
    let m = active.len();
    for a in 0..m {
        let before = active[(a + m - 1) % m].row;
        active[a].coupling = active[a].gain * dot(&jacobian[active[a].row], &response[before]);
    }
    // The sweeps, pipelined: a row's velocity J·q̇ is taken as
    // J·base + λ′·c, where q̇ = base + r′·λ′ after the row before it (its
    // response r′, new impulse λ′, coupling c), so that a row waits on the
    // last row's impulse for a multiply and a subtraction, not for the
    // update of every joint velocity and a dot product with them: the
    // sweeps are a chain of dependent rows, and that was most of its
    // length (docs/physics.md).
    let mut base = *velocity;
    let (mut last_impulse, mut last_response) = (0.0, VecN::<N>::zeros());
    for _ in 0..CONTACT_SWEEPS {
        // The sweep's largest impulse change and largest impulse.
        let (mut moved, mut largest) = (0.0f64, 0.0f64);
        for row in active.iter() {
            let (i, e) = (row.row / EDGES, row.row % EDGES);
            let lambda = contacts[i].impulse[e];
            // λ − (u + R·λ − target)·gain, u = J·base + λ′·c, arranged so
            // that λ′ comes in last.
            let settled = lambda - (row.regulariser * lambda - row.target) * row.gain;
            let new =
                (settled - row.gain * dot(&jacobian[row.row], &base) - row.coupling * last_impulse)
                    .max(0.0);
            // The joint velocities after the last row, less this row's
            // impulse so far.
            base = (base - response[row.row] * lambda) + last_response * last_impulse;
            last_impulse = new;
            last_response = response[row.row];
            contacts[i].impulse[e] = new;
            moved = moved.max((new - lambda).abs());
            largest = largest.max(new);
        }
        if moved <= CONTACT_TOLERANCE * largest {
            break;
        }
    }
    *velocity = base + last_response * last_impulse;
    // The joint impulse of the rows' impulses.
    let mut impulse = VecN::<N>::zeros();
    for row in active.iter() {
        impulse += jacobian[row.row] * contacts[row.row / EDGES].impulse[row.row % EDGES];
    }
    impulse
}

/// Guesses of the pushing rows the joint-space solve makes before it
/// leaves the contact impulses to the sweeps.
const ACTIVE_SET_TRIES: usize = 4;
/// How far a pushing row's spring 1/R (R its regulariser, which follows
/// the point's depth through MuJoCo's impedance) may drift from the one
/// factored, as a share of it, before the matrix is factored again; within
/// it the solve keeps the factored springs. Measured on the accuracy
/// bench's 297 robots: held over the whole step instead, the energy's p95
/// difference from MuJoCo went from 2.45 % to 2.72 %; held within 5 %, it
/// is 2.45 %, as when factored at every substep, for most of the speed.
const SPRING_DRIFT: f64 = 0.05;

/// The contact impulses of one substep solved exactly in joint space, when
/// the rows that push can be found in a few guesses, as MuJoCo's Newton
/// solver does: a soft row that pushes has the impulse
/// λ = (target − J·q̇)/R, so with a set S of pushing rows the velocities
/// solve (A + Σₛ Jᵀ·J/R)·q̇ = rhs + Σₛ Jᵀ·target/R, the system matrix with
/// each pushing row as a spring; a row is taken out of S if its impulse
/// comes out negative and into it if its velocity falls short of its
/// target (the complementarity of λ ≥ 0 and J·q̇ + R·λ ≥ target). The first
/// guess is the rows that pushed in the last substep, and mostly holds.
///
/// Where every pushing row moves joints on one path from the root (a
/// segment on the floor or an obstacle, or on a segment of its own
/// branch), the added terms keep the system matrix's tree sparsity and it
/// is factored along the tree; otherwise (a point between two branches)
/// it is factored whole, as if the tree were a chain. The factors are kept
/// over the step's substeps while the same rows push and their springs
/// stay within [`SPRING_DRIFT`] of those factored, so most substeps cost
/// one tree solve, where the sweeps made some 4 passes over ~11 rows in a
/// chain of dependent updates. Returns the joint impulse and leaves the
/// velocities and the points' impulses set, or None (nothing changed) if
/// a pivot was not positive or the guesses ran out: the sweeps take over.
/// Pinned joints keep the velocities `velocity` gives them.
fn solve_in_joint_space<const N: usize>(
    rows: &mut ContactRows<N>,
    system: &Reduced<N>,
    rhs: &VecN<N>,
    velocity: &mut VecN<N>,
    contacts: &mut [Contact<N>],
) -> Option<VecN<N>> {
    let (jacobian, active, pushing, shortfall) = (
        &rows.jacobian,
        &rows.active,
        &mut rows.pushing,
        &mut rows.shortfall,
    );
    let n = system.n;
    pushing.clear();
    pushing.extend(
        active
            .iter()
            .map(|a| contacts[a.row / EDGES].impulse[a.row % EDGES] > 0.0),
    );
    // The tree as a chain: every joint below every other, so that a matrix
    // of no sparsity is factored whole.
    let chain: [Option<usize>; N] = std::array::from_fn(|i| i.checked_sub(1));
    for _ in 0..ACTIVE_SET_TRIES {
        // The pushing rows, as positions in `active`.
        let pushed = &mut rows.pushed;
        pushed.clear();
        pushed.extend((0..active.len()).filter(|&a| pushing[a]));
        if pushed.iter().any(|&a| active[a].regulariser <= 0.0) {
            return None;
        }
        // The factors are kept while the same rows push and their springs
        // 1/R stay within `SPRING_DRIFT` of those factored; the solve then
        // keeps the factored springs (right-hand side and impulses alike).
        let kept = rows.springs_factored
            && rows.springs_of.len() == pushed.len()
            && rows
                .springs_of
                .iter()
                .zip(pushed.iter())
                .all(|(&(r, g), &a)| {
                    let row = &active[a];
                    r == row.row && (1.0 / row.regulariser - g).abs() <= SPRING_DRIFT * g
                });
        if !kept {
            let on_paths = pushed
                .iter()
                .all(|&a| rows.on_a_path[active[a].row / EDGES]);
            let parent = if on_paths { &system.parent } else { &chain };
            let matrix = &mut rows.springs.a;
            *matrix = system.a;
            rows.springs_of.clear();
            for &a in pushed.iter() {
                let row = &active[a];
                let (j, g) = (&jacobian[row.row], 1.0 / row.regulariser);
                rows.springs_of.push((row.row, g));
                for i in 0..n {
                    if j[i] == 0.0 {
                        continue;
                    }
                    let gi = j[i] * g;
                    matrix[(i, i)] += gi * j[i];
                    let mut up = parent[i];
                    while let Some(p) = up {
                        let coupling = gi * j[p];
                        matrix[(i, p)] += coupling;
                        matrix[(p, i)] += coupling;
                        up = parent[p];
                    }
                }
            }
            rows.springs.factor(system.kinds, n, parent);
            rows.springs_factored = true;
        }
        let springs = &rows.springs;
        if !springs.positive {
            return None;
        }
        // The pushing rows' springs as factored.
        let mut right = *rhs;
        for (&a, &(_, g)) in pushed.iter().zip(&rows.springs_of) {
            right += jacobian[active[a].row] * (active[a].target * g);
        }
        let solved = springs.solve(&right, velocity);
        let mut changed = false;
        shortfall.clear();
        for (a, row) in active.iter().enumerate() {
            let short = row.target - dot(&jacobian[row.row], &solved);
            shortfall.push(short);
            if pushing[a] && short < 0.0 {
                pushing[a] = false;
                changed = true;
            } else if !pushing[a] && short > 0.0 {
                pushing[a] = true;
                changed = true;
            }
        }
        if changed {
            continue;
        }
        for row in active.iter() {
            contacts[row.row / EDGES].impulse[row.row % EDGES] = 0.0;
        }
        let mut impulse = VecN::<N>::zeros();
        for (&a, &(r, g)) in pushed.iter().zip(&rows.springs_of) {
            let lambda = shortfall[a] * g;
            contacts[r / EDGES].impulse[r % EDGES] = lambda;
            impulse += jacobian[r] * lambda;
        }
        *velocity = solved;
        return Some(impulse);
    }
    None
}

/// a · b, summed as a tree of pairs (in a fixed order: the same bits
/// everywhere) rather than one running sum: the contact solve's inner loop
/// is a chain of these, and a running sum's eight dependent additions were
/// most of its time.
#[inline]
fn dot<const N: usize>(a: &VecN<N>, b: &VecN<N>) -> f64 {
    let p: [f64; N] = std::array::from_fn(|i| a[i] * b[i]);
    if N == MAX_JOINTS {
        return ((p[0] + p[4]) + (p[2] + p[6])) + ((p[1] + p[5]) + (p[3] + p[7]));
    }
    // The wide core: four running sums, then their pairs.
    let mut lanes = [0.0; 4];
    for (i, x) in p.iter().enumerate() {
        lanes[i % 4] += x;
    }
    (lanes[0] + lanes[2]) + (lanes[1] + lanes[3])
}

/// a·v = rhs restricted to the joints not pinned (joints at a limit keep a
/// given velocity; their rows' residual is the torque that holds them),
/// factored once for many right-hand sides. Past `n`, the unused joints
/// are pinned at 0.
///
/// The factorisation is Featherstone's LTDL (Rigid Body Dynamics
/// Algorithms, §6.5): a = Lᵀ·D·L with L unit lower-triangular and nonzero
/// only where a column's joint is an ancestor of the row's, so it costs the
/// sum over joints of their depth squared, not n³, and touches only the
/// tree's joints (written here because no linear-algebra crate exploits a
/// tree's sparsity; nalgebra's dense Cholesky on the padded 8 × 8 matrix
/// was most of a step's cost).
#[derive(Clone, Debug)]
struct Reduced<const N: usize> {
    n: usize,
    kinds: Kinds<N>,
    parent: [Option<usize>; N],
    /// The matrix's entries in the pinned joints' columns (for moving their
    /// prescribed velocities to the right-hand side).
    a: MatN<N>,
    /// L below the diagonal (row: the descendant), D on it.
    factor: [[f64; N]; N],
    /// False if a pivot was not positive: only for a non-finite state.
    positive: bool,
    /// Whether any of the tree's joints is pinned (most solves have none).
    any_pinned: bool,
    /// Whether `a`, `kinds`, `n` and `parent` are set but `factor` is not
    /// worked out yet ([`Reduced::defer`]).
    pending: bool,
}

impl<const N: usize> Default for Reduced<N> {
    /// No joints, nothing factored.
    fn default() -> Reduced<N> {
        Reduced {
            n: 0,
            kinds: Kinds {
                tracking: [false; N],
                pinned: [true; N],
            },
            parent: [None; N],
            a: MatN::<N>::zeros(),
            factor: [[0.0; N]; N],
            positive: false,
            any_pinned: false,
            pending: false,
        }
    }
}

impl<const N: usize> Reduced<N> {
    #[cfg(test)]
    fn new(a: &MatN<N>, kinds: Kinds<N>, n: usize, parent: &[Option<usize>; N]) -> Reduced<N> {
        let mut reduced = Reduced {
            a: *a,
            ..Reduced::default()
        };
        reduced.factor(kinds, n, parent);
        reduced
    }

    /// Factors the matrix in `self.a` for joints of `kinds` on the tree of
    /// `parent`, now.
    fn factor(&mut self, kinds: Kinds<N>, n: usize, parent: &[Option<usize>; N]) {
        self.defer(kinds, n, parent);
        self.factorise();
    }

    /// Factors the matrix in `self.a` for the joints `defer` recorded, in
    /// place (the core keeps one of these per matrix and refactors it;
    /// built anew and moved, its 1 KB was copied twice a factorisation).
    /// Only the entries the tree of `self.parent` reads are written; the
    /// others are never read.
    fn factorise(&mut self) {
        let (n, parent) = (self.n, &self.parent);
        let pinned = &self.kinds.pinned;
        let a = &self.a;
        let f = &mut self.factor;
        for i in 0..n {
            f[i][i] = if pinned[i] { 1.0 } else { a[(i, i)] };
            let mut j = parent[i];
            while let Some(p) = j {
                f[i][p] = if pinned[i] || pinned[p] {
                    0.0
                } else {
                    a[(i, p)]
                };
                j = parent[p];
            }
        }
        let mut positive = true;
        for k in (0..n).rev() {
            let pivot = f[k][k];
            // (Also false for a NaN.)
            if pivot.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                positive = false;
                break;
            }
            let mut i = parent[k];
            while let Some(ii) = i {
                let l = f[k][ii] / pivot;
                let mut j = Some(ii);
                while let Some(jj) = j {
                    f[ii][jj] -= l * f[k][jj];
                    j = parent[jj];
                }
                f[k][ii] = l;
                i = parent[ii];
            }
        }
        self.any_pinned = pinned.iter().take(n).any(|&p| p);
        self.positive = positive;
        self.pending = false;
    }

    /// Records the joints of `kinds` on the tree of `parent` for the matrix
    /// in `self.a`, to be factored by [`Reduced::factored`] when a solve
    /// first needs it.
    fn defer(&mut self, kinds: Kinds<N>, n: usize, parent: &[Option<usize>; N]) {
        self.n = n;
        self.kinds = kinds;
        self.parent = *parent;
        self.pending = true;
    }

    /// The factors, worked out now if they were deferred.
    fn factored(&mut self) -> &Reduced<N> {
        if self.pending {
            self.factorise();
        }
        self
    }

    /// The velocities, the pinned ones taken from `v`.
    fn solve(&self, rhs: &VecN<N>, v: &VecN<N>) -> VecN<N> {
        if !self.positive {
            return VecN::<N>::from_element(f64::NAN);
        }
        let (n, pinned, f) = (self.n, &self.kinds.pinned, &self.factor);
        let mut x = *rhs;
        if self.any_pinned {
            for j in (0..n).filter(|&j| pinned[j]) {
                if v[j] != 0.0 {
                    for i in 0..n {
                        if i != j {
                            x[i] -= self.a[(i, j)] * v[j];
                        }
                    }
                }
            }
            for j in 0..n {
                if pinned[j] {
                    x[j] = v[j];
                }
            }
        }
        for j in n..N {
            x[j] = 0.0;
        }
        // Lᵀ, leaves to root.
        for i in (0..n).rev() {
            let mut j = self.parent[i];
            while let Some(p) = j {
                x[p] -= f[i][p] * x[i];
                j = self.parent[p];
            }
        }
        for i in 0..n {
            x[i] /= f[i][i];
        }
        // L, root to leaves.
        for i in 0..n {
            let mut j = self.parent[i];
            while let Some(p) = j {
                x[i] -= f[i][p] * x[p];
                j = self.parent[p];
            }
        }
        x
    }

    /// The velocity change of a joint impulse `j` (pinned joints keep theirs).
    fn response(&self, j: &VecN<N>) -> VecN<N> {
        self.solve(j, &VecN::<N>::zeros())
    }
}

/// One episode of a robot that touches nothing but its base, on the core
/// ([`episode`] with contacts off): for the tests and the speed bench.
pub fn contact_free_episode(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
) -> Result<(Evaluation, Trace), TreeError> {
    let settings = PhysicsSettings {
        contacts: false,
        ..*settings
    };
    episode(plan, scenario, &settings).map(|o| (o.evaluation, o.trace))
}

/// What an episode on the core gives.
#[derive(Clone, Debug)]
pub struct CoreOutcome {
    pub evaluation: Evaluation,
    pub trace: Trace,
    /// Physics steps that began with two parts touching (or a part and
    /// the floor or an obstacle).
    pub contact_steps: u64,
    /// Where the time went; zeros unless asked for ([`timed_episode`]).
    pub timing: CoreTiming,
    /// The hinges' angles after every physics step; empty unless asked
    /// for ([`recorded_episode`]).
    pub step_angles: Vec<Vec<f64>>,
}

/// Where a core episode's time went.
#[derive(Clone, Copy, Debug, Default)]
pub struct CoreTiming {
    /// The controllers' targets and the servo setpoints.
    pub control: Duration,
    /// Forward kinematics, the mass matrix and bias forces, and the servo
    /// and limit solve of every substep (the contact solve apart).
    pub dynamics: Duration,
    /// The contact points found ([`crate::collide`]) and made rows.
    pub detection: Duration,
    /// The contact impulses solved (in joint space, or by the sweeps).
    pub contacts: Duration,
    /// Contact solves, and those of them left to the sweeps.
    pub contact_solves: u64,
    pub swept_solves: u64,
    /// The connection watch and the instability checks.
    pub watch: Duration,
    /// Light, energy and movement from the angles (rays and normals).
    pub scoring: Duration,
    pub total: Duration,
}

impl std::ops::AddAssign for CoreTiming {
    fn add_assign(&mut self, o: CoreTiming) {
        self.control += o.control;
        self.dynamics += o.dynamics;
        self.detection += o.detection;
        self.contacts += o.contacts;
        self.contact_solves += o.contact_solves;
        self.swept_solves += o.swept_solves;
        self.watch += o.watch;
        self.scoring += o.scoring;
        self.total += o.total;
    }
}

/// A clock read only when timing is asked for.
fn now(timed: bool) -> Option<Instant> {
    timed.then(Instant::now)
}

/// Adds the time since `start` (if timed) to `to`.
fn lap(start: Option<Instant>, to: &mut Duration) {
    if let Some(t) = start {
        *to += t.elapsed();
    }
}

/// The connection watch (docs/model.md §1), as the rapier path keeps it:
/// the load on each servo's connection is the momentum change of what
/// hangs on it, Σ m·(a − g) over its subtree, with the moment of those
/// forces about the hinge; on the base connection, the sum over the whole
/// robot. A connection over [`crate::sim::BREAK_FORCE`] or
/// [`crate::sim::BREAK_TORQUE`] for [`crate::sim::BREAK_STEPS`] physics
/// steps in a row breaks.
struct ConnectionWatch<const N: usize> {
    /// Each body's centre-of-mass velocity at the last step.
    previous: Option<[Vector3<f64>; N]>,
    /// Consecutive overloaded steps per servo connection, and the base's.
    overload: [u32; N],
    base_overload: u32,
    /// Whether a step whose loads are bounded far below the limits is
    /// passed without the sums (false: every step summed, for the test
    /// that holds the two ways equal).
    bounded: bool,
}

impl<const N: usize> ConnectionWatch<N> {
    fn new() -> ConnectionWatch<N> {
        ConnectionWatch {
            previous: None,
            overload: [0; N],
            base_overload: 0,
            bounded: true,
        }
    }

    /// Looks at the step that ended in `k`, `h` seconds long: a broken
    /// connection's description, if one broke.
    fn check(&mut self, tree: &Tree<N>, k: &Kinematics<N>, h: f64) -> Option<String> {
        let n = tree.n;
        let before = self.previous.replace(k.velocity)?;
        // Squared, to compare without square roots.
        let (limit_force, limit_torque) = (
            (crate::sim::BREAK_FORCE as f64).powi(2),
            (crate::sim::BREAK_TORQUE as f64).powi(2),
        );
        let per_second = 1.0 / h;
        let steps = crate::sim::BREAK_STEPS;
        // Each body's force, and each subtree's force and its moment about
        // the world origin.
        let mut force = [Vector3::zeros(); N];
        for j in 0..n {
            force[j] = ((k.velocity[j] - before[j]) * per_second - GRAVITY) * tree.mass[j];
        }
        // Every connection's load is at most the sum of the bodies' forces
        // (its torque at most that times the farthest a centre of mass can
        // lie from a hinge, twice the farthest either lies from the
        // origin). Far below the limits, as the load of any robot that is
        // not flying apart is, nothing is overloaded and the sums are not
        // made (with a margin far above their rounding; a NaN fails it).
        let mut sum = 0.0;
        let mut farthest = 0.0f64;
        for ((f, c), o) in force.iter().zip(&k.centre).zip(&k.origin).take(n) {
            sum += f.norm();
            farthest = farthest.max(c.norm_squared()).max(o.norm_squared());
        }
        let (spare_force, spare_torque) = (
            crate::sim::BREAK_FORCE as f64 * 0.999,
            crate::sim::BREAK_TORQUE as f64 * 0.999,
        );
        if self.bounded && sum <= spare_force && 2.0 * farthest.sqrt() * sum <= spare_torque {
            self.overload[..n].fill(0);
            self.base_overload = 0;
            return None;
        }
        let mut moment = [Vector3::zeros(); N];
        for j in 0..n {
            moment[j] = k.centre[j].cross(&force[j]);
        }
        let mut whole = Vector3::zeros();
        for j in (0..n).rev() {
            if let Some(p) = tree.parent[j] {
                let (f, m) = (force[j], moment[j]);
                force[p] += f;
                moment[p] += m;
            } else {
                whole += force[j];
            }
        }
        for j in 0..n {
            let torque = moment[j] - k.origin[j].cross(&force[j]);
            let over =
                force[j].norm_squared() > limit_force || torque.norm_squared() > limit_torque;
            self.overload[j] = if over { self.overload[j] + 1 } else { 0 };
            if self.overload[j] >= steps {
                return Some(format!(
                    "servo {} connection overloaded for {steps} steps",
                    j + 1
                ));
            }
        }
        let base = &mut self.base_overload;
        *base = if whole.norm_squared() > limit_force {
            *base + 1
        } else {
            0
        };
        if *base >= steps {
            return Some("base connection overloaded".into());
        }
        None
    }
}

/// One episode on the core: the servo setpoints slewed per physics step
/// of `settings.physics_dt`, `settings.core_substeps()` servo substeps in
/// each; with `settings.contacts`, [`crate::collide`] finds the contacts
/// of the robot's boxes (under the self-collision filter) at every physics
/// step and the core resolves them with friction `settings.friction`. The angles at every control step are scored as
/// every measured motion is (`score_motion`: light, energy, angular
/// movement, the trace). A non-finite state or a joint faster than the
/// settings' angular bound is `unstable`.
pub fn episode(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
) -> Result<CoreOutcome, TreeError> {
    episode_with(plan, scenario, settings, Record::default())
}

/// [`episode`] with the angles of every physics step kept
/// ([`CoreOutcome::step_angles`]): for audits of the motion between
/// control steps.
pub fn recorded_episode(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
) -> Result<CoreOutcome, TreeError> {
    episode_with(
        plan,
        scenario,
        settings,
        Record {
            every_step: true,
            ..Record::default()
        },
    )
}

/// What an episode keeps beside its evaluation.
#[derive(Clone, Copy, Debug, Default)]
struct Record {
    /// Where the time went.
    timed: bool,
    /// The angles after every physics step.
    every_step: bool,
}

/// [`episode`] with its time taken apart ([`CoreOutcome::timing`]): for
/// the speed bench (reading the clocks costs a few per cent).
pub fn timed_episode(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
) -> Result<CoreOutcome, TreeError> {
    episode_with(
        plan,
        scenario,
        settings,
        Record {
            timed: true,
            ..Record::default()
        },
    )
}

/// The episode of [`episode`] and [`timed_episode`]: per control step the
/// angles recorded, the controllers stepped, and the physics steps (the
/// contacts found, then [`Articulated::step_from`]), timed when `timed`.
/// Long because the timed and untimed episodes must be the same code.
fn episode_with(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
    record: Record,
) -> Result<CoreOutcome, TreeError> {
    if plan.joints.len() <= MAX_JOINTS {
        episode_on::<MAX_JOINTS>(plan, scenario, settings, record)
    } else {
        episode_on::<MAX_HINGES>(plan, scenario, settings, record)
    }
}

/// [`episode_with`] on the core `N` hinges wide.
fn episode_on<const N: usize>(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
    record: Record,
) -> Result<CoreOutcome, TreeError> {
    let timed = record.timed;
    let whole = Instant::now();
    let mut step_angles = Vec::new();
    let mut timing = CoreTiming::default();
    let n = plan.joints.len();
    let tree = Tree::<N>::new(plan, |j| ServoModel::of(plan, j, settings))?;
    let mut core = Articulated::new(tree);
    core.timed = timed;
    let mut collisions = settings.contacts.then(|| Collisions::new(plan));
    let mut watch = ConnectionWatch::new();
    let mut controllers: Vec<Controller> = plan
        .joints
        .iter()
        .map(|j| Controller::new(&j.controller, scenario.control_period))
        .collect();
    let substeps = settings.substeps(scenario.control_period) as usize;
    let outer = scenario.control_period / substeps as f64;
    let inner = settings.core_substeps();
    let mut setpoint = [0.0; N];
    let mut slew = [0.0; N];
    let mut steps = Vec::with_capacity(scenario.steps());
    let mut status = Status::Ok;
    let mut contacts = Vec::new();
    let mut contact_steps = 0;
    let mut kinematics = Kinematics::unset();
    'episode: for k in 0..scenario.steps() {
        let clock = now(timed);
        let angles: Vec<f64> = core.state.angle.iter().take(n).copied().collect();
        let targets: Vec<f64> = controllers
            .iter_mut()
            .zip(&plan.joints)
            .map(|(c, joint)| joint.target_angle(c.step()))
            .collect();
        steps.push((targets.clone(), angles));
        lap(clock, &mut timing.control);
        for _ in 0..substeps {
            let clock = now(timed);
            for j in 0..n {
                let max_step = plan.joints[j].max_speed * outer;
                slew[j] = (targets[j] - setpoint[j]).clamp(-max_step, max_step) / outer;
            }
            lap(clock, &mut timing.control);
            let clock = now(timed);
            core.tree.kinematics_into(&core.state, &mut kinematics);
            lap(clock, &mut timing.dynamics);
            let clock = now(timed);
            if let Some(broken) = watch.check(&core.tree, &kinematics, outer) {
                status = Status::Broken(format!(
                    "{broken} at t = {:.2} s",
                    k as f64 * scenario.control_period
                ));
                break 'episode;
            }
            lap(clock, &mut timing.watch);
            let clock = now(timed);
            if let Some(collisions) = collisions.as_mut() {
                collisions.find(&core.tree, &kinematics, &mut contacts);
                // Touching, not merely within the prediction distance (a
                // servo's bracket runs 1.5 mm from its own body).
                contact_steps += u64::from(contacts.iter().any(|c| c.gap <= 0.0));
            }
            lap(clock, &mut timing.detection);
            let clock = now(timed);
            core.step_from(
                &kinematics,
                outer / inner as f64,
                inner,
                &setpoint[..n],
                &slew[..n],
                &mut contacts,
                settings.friction as f64,
            );
            lap(clock, &mut timing.dynamics);
            let clock = now(timed);
            for j in 0..n {
                setpoint[j] += slew[j] * outer;
            }
            if record.every_step {
                step_angles.push(core.state.angle.iter().take(n).copied().collect());
            }
            let bound = settings.max_angular_speed as f64;
            if let Some(j) = (0..n).find(|&j| {
                !(core.state.angle[j].is_finite() && core.state.velocity[j].abs() <= bound)
            }) {
                status = Status::Unstable(format!(
                    "servo {} moved at {:.1} rad/s at t = {:.2} s",
                    j + 1,
                    core.state.velocity[j],
                    k as f64 * scenario.control_period
                ));
                break 'episode;
            }
            lap(clock, &mut timing.watch);
        }
    }
    // The contact solve ran inside the steps: it is the contacts' share.
    timing.contacts = core.contact_time;
    timing.contact_solves = core.rows.solves;
    timing.swept_solves = core.rows.swept;
    timing.dynamics = timing.dynamics.saturating_sub(core.contact_time);
    if !status.is_ok() {
        timing.total = whole.elapsed();
        return Ok(CoreOutcome {
            evaluation: Evaluation::failed(status),
            trace: Trace::default(),
            contact_steps,
            timing,
            step_angles,
        });
    }
    let clock = now(timed);
    let (evaluation, trace) = score_motion(plan, scenario, &steps);
    lap(clock, &mut timing.scoring);
    timing.total = whole.elapsed();
    Ok(CoreOutcome {
        evaluation,
        trace,
        contact_steps,
        timing,
        step_angles,
    })
}

/// The bare cost of the core's step on `plan`: as many physics steps as an
/// episode takes, the servos resting at 0, no contacts found or solved,
/// nothing scored. The speed bench sets a whole evaluation against it.
pub fn bare_steps(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
) -> Result<Duration, TreeError> {
    if plan.joints.len() <= MAX_JOINTS {
        bare_steps_on::<MAX_JOINTS>(plan, scenario, settings)
    } else {
        bare_steps_on::<MAX_HINGES>(plan, scenario, settings)
    }
}

fn bare_steps_on<const N: usize>(
    plan: &BodyPlan,
    scenario: &Scenario,
    settings: &PhysicsSettings,
) -> Result<Duration, TreeError> {
    let n = plan.joints.len();
    let tree = Tree::<N>::new(plan, |j| ServoModel::of(plan, j, settings))?;
    let mut core = Articulated::new(tree);
    let substeps = settings.substeps(scenario.control_period) as usize;
    let outer = scenario.control_period / substeps as f64;
    let inner = settings.core_substeps();
    let rest = [0.0; N];
    let mut kinematics = Kinematics::unset();
    let start = Instant::now();
    for _ in 0..scenario.steps() * substeps {
        core.tree.kinematics_into(&core.state, &mut kinematics);
        core.step_from(
            &kinematics,
            outer / inner as f64,
            inner,
            &rest[..n],
            &rest[..n],
            &mut [],
            0.0,
        );
    }
    Ok(start.elapsed())
}

/// The core's contacts: the detector's points as joint-space rows, with
/// the impulses of points that stay carried over.
struct Collisions {
    detector: Detector,
    points: Vec<ContactPoint>,
    previous: Vec<([u32; 4], [f64; EDGES])>,
}

/// How close a point must come to be reported, m: rapier's prediction
/// distance at the simulator's length unit (0.02 × 0.1 m).
const PREDICTION: f64 = 0.002;

impl Collisions {
    fn new(plan: &BodyPlan) -> Collisions {
        Collisions {
            detector: Detector::new(plan, PREDICTION),
            points: Vec::new(),
            previous: Vec::new(),
        }
    }

    /// Finds the contacts of the bodies where `k` puts them and writes
    /// every contact point as joint-space rows.
    fn find<const N: usize>(
        &mut self,
        tree: &Tree<N>,
        k: &Kinematics<N>,
        out: &mut Vec<Contact<N>>,
    ) {
        self.detector.find(&k.rotation, &k.origin, &mut self.points);
        // Warm starts survive for points that stay (the same pair and
        // features); a new point starts from no impulse.
        self.previous.clear();
        self.previous.extend(out.iter().map(|c| (c.key, c.impulse)));
        out.clear();
        for point in &self.points {
            out.push(contact_rows(
                tree,
                k,
                point,
                self.previous
                    .iter()
                    .find(|(key, _)| *key == point.key)
                    .map_or([0.0; EDGES], |(_, i)| *i),
            ));
        }
    }
}

/// A contact point as joint-space rows (normal and two tangents).
fn contact_rows<const N: usize>(
    tree: &Tree<N>,
    k: &Kinematics<N>,
    point: &ContactPoint,
    impulse: [f64; EDGES],
) -> Contact<N> {
    let [joint1, joint2] = point.joints;
    let normal = point.normal;
    let helper = if normal.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let t1 = normal.cross(&helper).normalize();
    let t2 = normal.cross(&t1);
    let directions = [normal, t1, t2];
    let second = tree.point_jacobians(k, joint2, &point.point, &directions);
    let first = tree.point_jacobians(k, joint1, &point.point, &directions);
    Contact {
        normal: second[0] - first[0],
        tangent: [second[1] - first[1], second[2] - first[2]],
        gap: point.gap,
        impulse,
        key: point.key,
        weight: point
            .joints
            .iter()
            .flatten()
            .map(|&j| tree.invweight[j])
            .sum(),
        one_body: point.joints.contains(&None),
    }
}

/// The contact points of `plan` with its joints at `angles`, found by the
/// core's detector, or (`rapier`) by rapier's collision pipeline on
/// kinematic copies of the segments: for the tests, which hold the one
/// against the other.
pub fn contact_points(
    plan: &BodyPlan,
    settings: &PhysicsSettings,
    angles: &[f64],
    rapier: bool,
) -> Result<Vec<ContactPoint>, TreeError> {
    let tree = Tree::<MAX_HINGES>::new(plan, |j| ServoModel::of(plan, j, settings))?;
    let mut state = State {
        angle: VecN::<MAX_HINGES>::zeros(),
        velocity: VecN::<MAX_HINGES>::zeros(),
    };
    for (j, a) in angles.iter().enumerate().take(tree.n) {
        state.angle[j] = *a;
    }
    let k = tree.kinematics(&state);
    let mut out = Vec::new();
    if rapier {
        RapierDetector::new(plan, settings).find(&k.rotation, &k.origin, &mut out);
    } else {
        Detector::new(plan, PREDICTION).find(&k.rotation, &k.origin, &mut out);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::catalogue::Caps;
    use pulvinus_common::genome::DEFAULT_LAYOUT;
    use pulvinus_common::{Environment, SeededRng, Variation, develop};
    use rand::{RngExt, SeedableRng};

    /// `rot_x` takes libm's `sincos`; the core's results were made with
    /// `sin` and `cos` apart, and must not move.
    #[test]
    fn sincos_gives_the_bits_of_sin_and_cos() {
        use rand::{RngExt, SeedableRng};
        let mut rng = pulvinus_common::SeededRng::seed_from_u64(3);
        let mut angles: Vec<f64> = vec![
            0.0,
            -0.0,
            1e-300,
            1e-9,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::FRAC_PI_2,
            std::f64::consts::PI,
            -100.0,
            1e6,
        ];
        angles.extend((0..200_000).map(|_| rng.random_range(-4.0..4.0)));
        angles.extend((0..20_000).map(|_| rng.random_range(-1e4..1e4)));
        for x in angles {
            let (s, c) = libm::sincos(x);
            assert_eq!(s.to_bits(), libm::sin(x).to_bits(), "sin {x}");
            assert_eq!(c.to_bits(), libm::cos(x).to_bits(), "cos {x}");
        }
    }

    /// The core is the same code at either width: robots of the paper's
    /// layout score the same bits on the core 18 hinges wide as on the
    /// narrow one (the padding's zeros change no sum).
    #[test]
    fn the_wide_core_scores_narrow_robots_to_the_bit() {
        let v = Variation::default();
        let mut rng = SeededRng::seed_from_u64(5);
        let settings = PhysicsSettings::default();
        let scenario = Scenario::default();
        let mut compared = 0;
        while compared < 12 {
            let genome = v.random_genome(&DEFAULT_LAYOUT, &mut rng);
            let plan = develop(&genome, Environment::Moving, &Caps::inventory()).unwrap();
            if plan.joints.is_empty() {
                continue;
            }
            let run = |wide: bool| {
                let f = if wide {
                    episode_on::<MAX_HINGES>
                } else {
                    episode_on::<MAX_JOINTS>
                };
                f(&plan, &scenario, &settings, Record::default()).unwrap()
            };
            let (narrow, wide) = (run(false), run(true));
            assert_eq!(narrow.evaluation, wide.evaluation, "robot {compared}");
            assert_eq!(narrow.trace, wide.trace);
            compared += 1;
        }
    }

    /// The connection watch breaks a connection shaken past the break
    /// force for [`crate::sim::BREAK_STEPS`] steps in a row, and not a
    /// robot at rest or one shaken for a step fewer.
    /// A random robot in the stationary light with a count of hinges in
    /// `joints`.
    fn random_plan(rng: &mut SeededRng, joints: std::ops::RangeInclusive<usize>) -> BodyPlan {
        let v = Variation::default();
        loop {
            let g = v.random_genome(&DEFAULT_LAYOUT, rng);
            let plan = develop(&g, Environment::Stationary, &Caps::inventory()).unwrap();
            if joints.contains(&plan.joints.len()) {
                return plan;
            }
        }
    }

    #[test]
    fn the_connection_watch_breaks_what_is_overloaded() {
        let mut rng = SeededRng::seed_from_u64(5);
        let plan = random_plan(&mut rng, 2..=MAX_JOINTS);
        let settings = PhysicsSettings::default();
        let tree = Tree::new(&plan, |j| ServoModel::of(&plan, j, &settings)).unwrap();
        let rest = tree.kinematics(&State {
            angle: Vec8::zeros(),
            velocity: Vec8::zeros(),
        });
        let h = 0.005;
        let mut watch = ConnectionWatch::new();
        for _ in 0..1000 {
            assert_eq!(watch.check(&tree, &rest, h), None);
        }
        // The last body's velocity flips by 2 · 1e4 m/s each step: an
        // acceleration of 4e6 m/s², far past the break force.
        let shaken = |step: u32| {
            let mut k = rest;
            let last = tree.joints() - 1;
            k.velocity[last].z = if step.is_multiple_of(2) { 1e4 } else { -1e4 };
            k
        };
        let steps = crate::sim::BREAK_STEPS;
        let mut watch = ConnectionWatch::new();
        watch.check(&tree, &rest, h);
        for step in 0..steps - 1 {
            assert_eq!(watch.check(&tree, &shaken(step), h), None, "step {step}");
        }
        // A step at the same velocity (no acceleration) resets the count.
        assert_eq!(watch.check(&tree, &shaken(steps - 2), h), None, "a pause");
        for step in steps - 1..2 * steps - 2 {
            assert_eq!(watch.check(&tree, &shaken(step), h), None, "step {step}");
        }
        let broken = watch
            .check(&tree, &shaken(2 * steps - 2), h)
            .expect("broken");
        assert!(broken.contains("overloaded"), "{broken}");
    }

    /// Passing the steps whose loads are bounded far below the limits
    /// changes no verdict: with random loads on every body, from far below
    /// the limits to past them, the watch gives what it gives when every
    /// step is summed, step by step.
    #[test]
    fn the_connection_watch_bound_changes_no_verdict() {
        let mut rng = SeededRng::seed_from_u64(11);
        let (mut broken, mut passed) = (0, 0);
        for _ in 0..40 {
            let plan = random_plan(&mut rng, 1..=MAX_JOINTS);
            let settings = PhysicsSettings::default();
            let tree = Tree::new(&plan, |j| ServoModel::of(&plan, j, &settings)).unwrap();
            let n = tree.joints();
            let (mut fast, mut summed) = (ConnectionWatch::new(), ConnectionWatch::new());
            summed.bounded = false;
            // Velocities whose changes over a 5 ms step give accelerations
            // past 1e6 m/s² on a body of some 0.1 kg: past the limits.
            let scale = libm::pow(10.0, rng.random_range(-2.0..4.0));
            for step in 0..400 {
                let mut k = tree.kinematics(&State {
                    angle: VecN::from_fn(|j, _| {
                        if j < n {
                            rng.random_range(-1.5..1.5)
                        } else {
                            0.0
                        }
                    }),
                    velocity: Vec8::zeros(),
                });
                for j in 0..n {
                    k.velocity[j] = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0) * scale);
                }
                let (a, b) = (fast.check(&tree, &k, 0.005), summed.check(&tree, &k, 0.005));
                assert_eq!(a, b, "step {step} at scale {scale}");
                if a.is_some() {
                    broken += 1;
                    break;
                }
                passed += 1;
            }
        }
        assert!(
            broken > 3 && passed > 4000,
            "{broken} broken, {passed} steps"
        );
    }

    /// A random tree of 1 to 8 joints and a symmetric positive definite
    /// matrix with its sparsity: a = Lᵀ·D·L, L unit lower-triangular on the
    /// tree's ancestors (entries within ±`coupling`), D's pivots drawn from
    /// `pivots`.
    fn random_tree(
        rng: &mut rand::rngs::StdRng,
        coupling: f64,
        pivots: std::ops::Range<f64>,
    ) -> (usize, [Option<usize>; MAX_JOINTS], Mat8) {
        let n = rng.random_range(1..=MAX_JOINTS);
        let mut parent = [None; MAX_JOINTS];
        for (j, p) in parent.iter_mut().enumerate().take(n).skip(1) {
            *p = rng.random_bool(0.8).then(|| rng.random_range(0..j));
        }
        let mut l = Mat8::identity();
        for i in 0..n {
            let mut j = parent[i];
            while let Some(p) = j {
                l[(i, p)] = rng.random_range(-coupling..coupling);
                j = parent[p];
            }
        }
        let d = Mat8::from_diagonal(&Vec8::from_fn(|_, _| rng.random_range(pivots.clone())));
        (n, parent, l.transpose() * d * l)
    }

    /// The tree factorisation solves what nalgebra's dense Cholesky solves,
    /// pinned joints and all, on random trees with tree-sparse SPD matrices.
    #[test]
    fn the_tree_factorisation_matches_a_dense_solve() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(6);
        for case in 0..500 {
            let (n, parent, a) = random_tree(&mut rng, 2.0, 0.01..3.0);
            let mut kinds = Kinds {
                tracking: [false; MAX_JOINTS],
                pinned: [true; MAX_JOINTS],
            };
            for p in kinds.pinned.iter_mut().take(n) {
                *p = rng.random_bool(0.25);
            }
            let rhs = random_joints(&mut rng, n, -1.0..1.0, |_| true);
            let given = random_joints(&mut rng, n, -1.0..1.0, |i| kinds.pinned[i]);
            let ours = Reduced::new(&a, kinds, n, &parent).solve(&rhs, &given);
            // The same system, dense: the free joints' rows with the pinned
            // velocities moved to the right.
            let mut dense = a;
            let mut b = rhs - a * given;
            for j in 0..MAX_JOINTS {
                if kinds.pinned[j] {
                    for i in 0..MAX_JOINTS {
                        dense[(i, j)] = 0.0;
                        dense[(j, i)] = 0.0;
                    }
                    dense[(j, j)] = 1.0;
                    b[j] = given[j];
                }
            }
            let expected = dense.cholesky().expect("positive definite").solve(&b);
            let scale = expected.amax().max(1.0);
            assert!(
                (ours - expected).amax() <= 1e-9 * scale,
                "case {case}: n {n}, parents {parent:?}, pinned {:?}: {ours} vs {expected}",
                kinds.pinned
            );
        }
    }

    /// A joint-space vector with random entries from `range` where `pick`
    /// says, among the first `n`, and 0 elsewhere.
    fn random_joints(
        rng: &mut rand::rngs::StdRng,
        n: usize,
        range: std::ops::Range<f64>,
        pick: impl Fn(usize) -> bool,
    ) -> Vec8 {
        Vec8::from_fn(|i, _| {
            if i < n && pick(i) {
                rng.random_range(range.clone())
            } else {
                0.0
            }
        })
    }

    /// The joint-space contact solve's impulses are the soft rows'
    /// complementarity solution (λ ≥ 0, J·q̇ + R·λ ≥ target, the two
    /// complementary, q̇ = A⁻¹·(rhs + Jᵀ·λ)), on random trees with pinned
    /// joints and random contact points, those that move joints off one
    /// path from the root (between branches) included; and it is the
    /// solve taken in most cases, the sweeps left the rest. Each case
    /// solves two substeps, the second with the points moved on and a new
    /// start, so that it also solves with the factors kept from the first:
    /// there R is the factored spring's, within `SPRING_DRIFT` of the row's
    /// own.
    #[test]
    fn the_joint_space_contact_solve_meets_the_complementarity_conditions() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (mut exact, mut touching, mut off_path, mut kept) = (0, 0, 0, 0);
        for case in 0..2000 {
            let (n, parent, a) = random_tree(&mut rng, 1.0, 1e-4..1e-2);
            let mut kinds = Kinds {
                tracking: [false; MAX_JOINTS],
                pinned: [true; MAX_JOINTS],
            };
            for p in kinds.pinned.iter_mut().take(n) {
                *p = rng.random_bool(0.15);
            }
            let mut system = Reduced::new(&a, kinds, n, &parent);
            // A point moves the joints above one segment, or above two
            // (a point between two segments).
            let above = |j: usize| {
                let mut on = [false; MAX_JOINTS];
                let mut at = Some(j);
                while let Some(p) = at {
                    on[p] = true;
                    at = parent[p];
                }
                on
            };
            let points = rng.random_range(1..=6);
            let mut contacts: Vec<Contact> = (0..points)
                .map(|_| {
                    let mut on = above(rng.random_range(0..n));
                    if rng.random_bool(0.3) {
                        let other = above(rng.random_range(0..n));
                        for j in 0..MAX_JOINTS {
                            on[j] |= other[j];
                        }
                    }
                    let mut row = || random_joints(&mut rng, n, -0.2..0.2, |i| on[i]);
                    let (normal, tangent) = (row(), [row(), row()]);
                    Contact {
                        normal,
                        tangent,
                        gap: rng.random_range(-2e-3..1e-3),
                        impulse: std::array::from_fn(|_| {
                            if rng.random_bool(0.5) {
                                rng.random_range(0.0..1e-3)
                            } else {
                                0.0
                            }
                        }),
                        key: [0; 4],
                        weight: rng.random_range(5.0..50.0),
                        // Some join two branches: the rows' joints are
                        // looked at.
                        one_body: false,
                    }
                })
                .collect();
            let mut rows = ContactRows::default();
            rows.reset(points);
            let h = 1e-3;
            for substep in 0..2 {
                let rhs = random_joints(&mut rng, n, -1e-3..1e-3, |_| true);
                let given = random_joints(&mut rng, n, -1.0..1.0, |i| kinds.pinned[i]);
                let start = random_joints(&mut rng, n, -1.0..1.0, |_| true);
                let free = system.solve(&rhs, &given);
                let mut velocity = given;
                let swept = rows.swept;
                let impulse = solve_contacts(
                    &mut rows,
                    &mut system,
                    &rhs,
                    h,
                    &start,
                    &mut velocity,
                    &mut contacts,
                    0.5,
                );
                let label = format!("case {case}, substep {substep}");
                if rows.active.is_empty() {
                    assert_eq!(velocity, free, "{label}: nothing touches");
                    break;
                }
                touching += 1;
                off_path += usize::from(rows.on_a_path.iter().any(|&on| !on));
                if rows.swept > swept {
                    continue;
                }
                exact += 1;
                let mut joint_impulse = Vec8::zeros();
                for row in &rows.active {
                    let lambda = contacts[row.row / EDGES].impulse[row.row % EDGES];
                    let j = &rows.jacobian[row.row];
                    joint_impulse += j * lambda;
                    // A pushing row's R is the spring it was solved with.
                    let regulariser = rows
                        .springs_of
                        .iter()
                        .find(|&&(r, _)| r == row.row)
                        .map_or(row.regulariser, |&(_, g)| 1.0 / g);
                    if lambda > 0.0 {
                        let drift = (regulariser / row.regulariser - 1.0).abs();
                        assert!(drift <= 1.1 * SPRING_DRIFT, "{label}: R drifted {drift}");
                        kept += usize::from(regulariser != row.regulariser);
                    }
                    let slack = j.dot(&velocity) + regulariser * lambda - row.target;
                    let scale = row.target.abs().max(1e-6);
                    assert!(lambda >= 0.0, "{label}: λ {lambda}");
                    assert!(slack >= -1e-9 * scale, "{label}: slack {slack}");
                    assert!(
                        (lambda * slack).abs() <= 1e-9 * scale * lambda.max(1e-6),
                        "{label}: λ {lambda}, slack {slack}"
                    );
                }
                assert!((joint_impulse - impulse).amax() <= 1e-12, "{label}");
                let expected = system.solve(&(rhs + joint_impulse), &given);
                let scale = expected.amax().max(1.0);
                assert!(
                    (velocity - expected).amax() <= 1e-9 * scale,
                    "{label}: {velocity} vs {expected}"
                );
                // The points move on by the substep's velocities.
                for c in contacts.iter_mut() {
                    c.gap += h * c.normal.dot(&velocity);
                }
            }
        }
        // (These first guesses are random impulses; in episodes, where
        // they are the last substep's, the sweeps take about 1 solve in
        // 1 000: the speed bench says.)
        assert!(
            exact * 100 >= touching * 90,
            "{exact} of {touching} solved exactly"
        );
        assert!(
            off_path >= touching / 10,
            "{off_path} of {touching} off one path"
        );
        assert!(kept >= 100, "{kept} rows solved with kept factors");
        eprintln!(
            "{exact} of {touching} solved exactly, {off_path} off one path, {kept} pushing rows on kept factors"
        );
    }
}
