//! An independent reference for the servo dynamics: the Lagrangian
//! equations of motion of a fixed-base tree of rigid segments, with the
//! servo model of docs/model.md §2 as the only joint torque, integrated with
//! classical Runge–Kutta at a small fixed step.
//!
//! It shares nothing with rapier (or with a future articulated-body core):
//! the mass matrix is assembled from each segment's Jacobian,
//! M(q) = Σ m Jvᵀ Jv + Jωᵀ I Jω; the Coriolis and centrifugal terms come from
//! the Christoffel symbols, with ∂M/∂q by central differences; gravity is the
//! exact generalised force Σ m Jvᵀ g. Its forward kinematics are written here
//! too, from the body plan's rest frames (hinge at the child segment's
//! frame origin, axis along its x). There are no contacts and no joint
//! limits: it applies to robots that touch nothing but their base and stay
//! inside ±90°, which [`Reference::within_limits`] reports.
//!
//! The servo: a setpoint s slews toward the control step's target at the
//! servo's top speed; the torque is
//! τ = clamp(k·(s − q) + d·(ṡ − q̇), ±τmax), nothing else.

#![allow(dead_code)]

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Point3, Translation3, Unit, Vector3};
use pulvinus_common::BodyPlan;
use pulvinus_common::controller::Controller;
use pulvinus_common::scenario::Scenario;

const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// The servo model's parameters.
#[derive(Clone, Copy, Debug)]
pub struct Servo {
    pub stiffness: f64,
    pub damping: f64,
    pub max_torque: f64,
    pub max_speed: f64,
    /// The motor's back-EMF, N·m·s/rad: −b·θ̇ beside the capped torque.
    pub back_emf: f64,
}

impl Servo {
    /// The servo model of `plan`'s servos (all alike) under `settings`.
    pub fn of(plan: &BodyPlan, settings: &pulvinus_worker::PhysicsSettings) -> Servo {
        let joint = &plan.joints[0];
        Servo {
            stiffness: settings.stiffness as f64,
            damping: settings.damping as f64,
            max_torque: joint.max_torque,
            max_speed: joint.max_speed,
            back_emf: joint.back_emf(),
        }
    }
}

struct Body {
    parent: Option<usize>,
    joint: Option<usize>,
    /// Hinge point and axis at rest, world frame.
    anchor: Point3<f64>,
    axis: Vector3<f64>,
    mass: f64,
    /// Centre of mass and inertia about it at rest, world frame.
    centre: Point3<f64>,
    inertia: Matrix3<f64>,
    /// Joints from the root down to this body's own.
    chain: Vec<usize>,
}

/// The robot's equations of motion.
pub struct Model {
    bodies: Vec<Body>,
    joints: usize,
}

impl Model {
    pub fn new(plan: &BodyPlan) -> Model {
        let mut bodies: Vec<Body> = Vec::with_capacity(plan.segments.len());
        for seg in &plan.segments {
            let shapes: Vec<_> = plan.shapes.iter().filter(|x| x.segment == seg.id).collect();
            let mass: f64 = shapes.iter().map(|x| x.mass).sum();
            let centre = if mass > 0.0 {
                Point3::from(
                    shapes
                        .iter()
                        .map(|x| x.obb.pose.translation.vector * x.mass)
                        .sum::<Vector3<f64>>()
                        / mass,
                )
            } else {
                Point3::from(seg.frame.translation.vector)
            };
            let mut inertia = Matrix3::zeros();
            for x in &shapes {
                let (h, m) = (x.obb.half_extents, x.mass);
                let own = Matrix3::from_diagonal(&Vector3::new(
                    m / 3.0 * (h.y * h.y + h.z * h.z),
                    m / 3.0 * (h.x * h.x + h.z * h.z),
                    m / 3.0 * (h.x * h.x + h.y * h.y),
                ));
                let r = x.obb.pose.rotation.to_rotation_matrix().into_inner();
                let d = x.obb.pose.translation.vector - centre.coords;
                inertia += r * own * r.transpose()
                    + (Matrix3::identity() * d.dot(&d) - d * d.transpose()) * m;
            }
            let chain = match seg.parent {
                Some(p) => {
                    let mut c = bodies[p].chain.clone();
                    c.extend(seg.joint);
                    c
                }
                None => vec![],
            };
            bodies.push(Body {
                parent: seg.parent,
                joint: seg.joint,
                anchor: Point3::from(seg.frame.translation.vector),
                axis: seg.frame.rotation * Vector3::x(),
                mass,
                centre,
                inertia,
                chain,
            });
        }
        Model {
            bodies,
            joints: plan.joints.len(),
        }
    }

    /// Each body's displacement from its rest pose (world frame).
    fn displacements(&self, q: &DVector<f64>) -> Vec<Isometry3<f64>> {
        let mut out: Vec<Isometry3<f64>> = Vec::with_capacity(self.bodies.len());
        for b in &self.bodies {
            let x = match (b.parent, b.joint) {
                (Some(p), Some(j)) => {
                    let about_hinge = Translation3::from(b.anchor.coords)
                        * pulvinus_common::geometry::rotation_about(
                            &Unit::new_normalize(b.axis),
                            q[j],
                        )
                        * Translation3::from(-b.anchor.coords);
                    out[p] * about_hinge
                }
                _ => Isometry3::identity(),
            };
            out.push(x);
        }
        out
    }

    /// Mass matrix and gravity's generalised force at q.
    pub fn mass_and_gravity(&self, q: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.joints;
        let x = self.displacements(q);
        // Current hinge points and axes of every joint.
        let mut anchor = vec![Point3::origin(); n];
        let mut axis = vec![Vector3::zeros(); n];
        for body in &self.bodies {
            if let (Some(p), Some(j)) = (body.parent, body.joint) {
                anchor[j] = x[p] * body.anchor;
                axis[j] = x[p].rotation * body.axis;
            }
        }
        let mut mass = DMatrix::zeros(n, n);
        let mut gravity = DVector::zeros(n);
        let mut jv = vec![Vector3::zeros(); n];
        let mut jw = vec![Vector3::zeros(); n];
        for (b, body) in self.bodies.iter().enumerate() {
            if body.mass == 0.0 || body.chain.is_empty() {
                continue;
            }
            let c = x[b] * body.centre;
            let r = x[b].rotation.to_rotation_matrix().into_inner();
            let inertia = r * body.inertia * r.transpose();
            for &j in &body.chain {
                jw[j] = axis[j];
                jv[j] = axis[j].cross(&(c - anchor[j]));
            }
            for &i in &body.chain {
                gravity[i] += body.mass * jv[i].dot(&GRAVITY);
                for &j in &body.chain {
                    mass[(i, j)] += body.mass * jv[i].dot(&jv[j]) + jw[i].dot(&(inertia * jw[j]));
                }
            }
        }
        (mass, gravity)
    }

    /// Joint accelerations under joint torques `tau`.
    pub fn acceleration(
        &self,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        tau: &DVector<f64>,
    ) -> DVector<f64> {
        let n = self.joints;
        let (mass, gravity) = self.mass_and_gravity(q);
        // Christoffel terms: c_i = Σ_jk (∂M_ij/∂q_k − ½ ∂M_jk/∂q_i) q̇_j q̇_k.
        const EPS: f64 = 1e-6;
        let mut dm = Vec::with_capacity(n);
        for k in 0..n {
            let mut plus = q.clone();
            let mut minus = q.clone();
            plus[k] += EPS;
            minus[k] -= EPS;
            dm.push(
                (self.mass_and_gravity(&plus).0 - self.mass_and_gravity(&minus).0) / (2.0 * EPS),
            );
        }
        let mut bias = DVector::zeros(n);
        for i in 0..n {
            let mut c = 0.0;
            for k in 0..n {
                for j in 0..n {
                    c += (dm[k][(i, j)] - 0.5 * dm[i][(j, k)]) * qd[j] * qd[k];
                }
            }
            bias[i] = c;
        }
        let rhs = tau + gravity - bias;
        mass.cholesky()
            .expect("a mass matrix is positive definite")
            .solve(&rhs)
    }
}

/// A reference episode: angles at every control step, as the simulator
/// measures them (before the step's targets are applied).
pub struct Reference {
    /// angles[k][j]: servo j at t = k·dt, rad.
    pub angles: Vec<Vec<f64>>,
    /// Largest |angle| reached at any integration step, rad.
    pub largest_angle: f64,
    /// Per servo, the integration steps that began with its torque at
    /// the cap.
    pub saturated_steps: Vec<usize>,
}

impl Reference {
    /// Whether the motion stayed inside the ±90° limits (which this
    /// reference does not model), with `margin` rad to spare.
    pub fn within_limits(&self, margin: f64) -> bool {
        self.largest_angle < std::f64::consts::FRAC_PI_2 - margin
    }
}

/// Runs the plan's own controllers through the scenario's episode, the
/// physics every `h` seconds (a whole fraction of the control period).
pub fn simulate(plan: &BodyPlan, scenario: &Scenario, servo: Servo, h: f64) -> Reference {
    let model = Model::new(plan);
    let n = plan.joints.len();
    let mut controllers: Vec<Controller> = plan
        .joints
        .iter()
        .map(|j| Controller::new(&j.controller, scenario.control_period))
        .collect();
    let substeps = (scenario.control_period / h).round() as usize;
    let h = scenario.control_period / substeps as f64;
    let max_step = servo.max_speed * h;
    let mut q = DVector::zeros(n);
    let mut qd = DVector::zeros(n);
    let mut setpoint = DVector::<f64>::zeros(n);
    let mut angles = Vec::with_capacity(scenario.steps());
    let mut largest = 0.0f64;
    let mut saturated = vec![0; n];
    for _ in 0..scenario.steps() {
        angles.push(q.iter().copied().collect());
        let targets: Vec<f64> = controllers
            .iter_mut()
            .map(|c| Controller::target_angle(c.step()))
            .collect();
        for _ in 0..substeps {
            // The setpoint moves linearly over the step, at slew speed ṡ.
            let slew = DVector::from_iterator(
                n,
                (0..n).map(|j| (targets[j] - setpoint[j]).clamp(-max_step, max_step) / h),
            );
            let torque = |s: f64, q: &DVector<f64>, qd: &DVector<f64>| {
                DVector::from_iterator(
                    n,
                    (0..n).map(|j| {
                        (servo.stiffness * (setpoint[j] + slew[j] * s - q[j])
                            + servo.damping * (slew[j] - qd[j]))
                            .clamp(-servo.max_torque, servo.max_torque)
                            - servo.back_emf * qd[j]
                    }),
                )
            };
            let f = |s: f64, q: &DVector<f64>, qd: &DVector<f64>| {
                model.acceleration(q, qd, &torque(s, q, qd))
            };
            for (j, count) in saturated.iter_mut().enumerate() {
                let spring: f64 =
                    servo.stiffness * (setpoint[j] - q[j]) + servo.damping * (slew[j] - qd[j]);
                *count += usize::from(spring.abs() > servo.max_torque);
            }
            let k1v = qd.clone();
            let k1a = f(0.0, &q, &qd);
            let k2v = &qd + &k1a * (h / 2.0);
            let k2a = f(h / 2.0, &(&q + &k1v * (h / 2.0)), &k2v);
            let k3v = &qd + &k2a * (h / 2.0);
            let k3a = f(h / 2.0, &(&q + &k2v * (h / 2.0)), &k3v);
            let k4v = &qd + &k3a * h;
            let k4a = f(h, &(&q + &k3v * h), &k4v);
            q += (k1v + &k2v * 2.0 + &k3v * 2.0 + k4v) * (h / 6.0);
            qd += (k1a + k2a * 2.0 + k3a * 2.0 + k4a) * (h / 6.0);
            setpoint += &slew * h;
            largest = largest.max(q.amax());
        }
    }
    Reference {
        angles,
        largest_angle: largest,
        saturated_steps: saturated,
    }
}
