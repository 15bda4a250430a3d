//! Pictures of robots: a body plan drawn in 3D as SVG (vector, for papers)
//! and rasterised to PNG with resvg.
//!
//! A fixed orthographic camera looks down on the robot from the front
//! right (azimuth about −30° from −y, 30° above the horizon). Every box of
//! the robot, and the environment's obstacles (translucent grey), is drawn
//! by its faces that turn toward the camera, boxes painted far to near,
//! flat-shaded by a fixed key light. Modules
//! take their genome state's colour, as in the paper's figures; solar
//! panels are dark blue with a cell grid, so they stand out whatever their
//! module's colour. A light-grey floor patch sits under the base, and the
//! environment's light is a yellow sun, drawn where it is when it fits the
//! frame, else at the frame's edge in its direction with a dashed line
//! from the robot toward it.
//!
//! Boxes of a developed robot do not overlap, so ordering boxes by depth
//! paints them correctly but in rare cyclic arrangements; the renderer
//! reports the pixel positions of what it drew so tests can look there.

use super::hex_colour;
use nalgebra::{Point3, Vector3};
use pulvinus_common::BodyPlan;
use pulvinus_common::geometry::Obb;
use std::fmt::Write;

/// Colour of a solar panel's surface.
pub const PANEL_COLOUR: [u8; 3] = [28, 44, 86];
/// Colour of the sun.
pub const SUN_COLOUR: [u8; 3] = [255, 196, 0];
/// Colour of the background.
pub const BACKGROUND: [u8; 3] = [255, 255, 255];

/// Where things landed in the picture, in pixels.
#[derive(Clone, Debug, Default)]
pub struct Landmarks {
    /// Centre of each panel's top face, when that face is drawn.
    pub panels: Vec<Option<(f64, f64)>>,
    /// Centre of the sun.
    pub sun: (f64, f64),
    /// Whether the sun is at its true place (else at the frame's edge).
    pub sun_in_frame: bool,
}

/// A finished picture.
pub struct Picture {
    pub svg: String,
    pub width: u32,
    pub height: u32,
    /// Where things landed: what tests look at.
    #[cfg_attr(not(test), allow(dead_code))]
    pub landmarks: Landmarks,
}

#[derive(Clone, Copy)]
struct Camera {
    right: Vector3<f64>,
    up: Vector3<f64>,
    forward: Vector3<f64>,
}

impl Camera {
    fn fixed() -> Self {
        // From the front right, above: the camera sits along `towards`.
        let towards = Vector3::new(0.55, -0.95, 0.64).normalize();
        let forward = -towards;
        let right = forward.cross(&Vector3::z()).normalize();
        let up = right.cross(&forward);
        Camera { right, up, forward }
    }

    /// Screen coordinates (x right, y up, in metres) and depth.
    fn project(&self, p: &Point3<f64>) -> (f64, f64, f64) {
        let v = p.coords;
        (v.dot(&self.right), v.dot(&self.up), v.dot(&self.forward))
    }
}

/// One polygon to paint.
#[derive(Clone)]
struct Face {
    depth: f64,
    corners: [Point3<f64>; 4],
    fill: [u8; 3],
    opacity: f64,
    panel_grid: bool,
    /// Outlined as the module an assembly step adds.
    outlined: bool,
}

/// The faces of a box: corners in order around each face, outward normals.
fn faces(obb: &Obb) -> Vec<([Point3<f64>; 4], Vector3<f64>)> {
    let h = obb.half_extents;
    let corner = |sx: f64, sy: f64, sz: f64| obb.pose * Point3::new(sx * h.x, sy * h.y, sz * h.z);
    let axes = obb.axes();
    let mut out = vec![];
    for (axis, normal) in axes.iter().enumerate() {
        for sign in [-1.0, 1.0] {
            // Two other axes, in an order that walks around the face.
            let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
            let at = |u: f64, v: f64| {
                let mut s = [0.0; 3];
                s[axis] = sign;
                s[a] = u;
                s[b] = v;
                corner(s[0], s[1], s[2])
            };
            out.push((
                [at(-1.0, -1.0), at(1.0, -1.0), at(1.0, 1.0), at(-1.0, 1.0)],
                normal * sign,
            ));
        }
    }
    out
}

fn shade(colour: [u8; 3], normal: &Vector3<f64>) -> [u8; 3] {
    let key = Vector3::new(0.3, -0.5, 0.8).normalize();
    let k = 0.55 + 0.45 * normal.dot(&key).max(0.0);
    colour.map(|c| (c as f64 * k).round().clamp(0.0, 255.0) as u8)
}

/// Draws `plan` with its joints at `angles`, the light where it is at
/// `light_time` of an episode of `episode` s.
pub fn render(plan: &BodyPlan, angles: &[f64], light_time: f64, episode: f64) -> Picture {
    render_with(plan, angles, light_time, episode, &Annotations::default())
}

/// What a picture adds to the robot: for build sheets.
#[derive(Clone, Debug, Default)]
pub struct Annotations {
    /// Draw only modules 0..=n (an assembly step), module n outlined in
    /// [`NEW_MODULE`].
    pub upto: Option<usize>,
    /// Each module's number (development order) on it.
    pub numbers: bool,
}

/// The outline of the module an assembly step adds.
pub const NEW_MODULE: [u8; 3] = [230, 90, 0];

/// [`render`] with annotations. The stages: the scene's faces, ordered
/// far to near; the frame that fits them; the faces drawn; the panels'
/// landmarks; the sun; the module numbers.
pub fn render_with(
    plan: &BodyPlan,
    angles: &[f64],
    light_time: f64,
    episode: f64,
    annotations: &Annotations,
) -> Picture {
    let camera = Camera::fixed();
    let shapes = plan.shapes_at(angles);
    let polygons = scene(plan, &shapes, &camera, annotations);
    let frame = Frame::fit(&polygons, camera, 800, 800, 50.0);
    let light = plan.environment.light_position(light_time, episode);
    draw(plan, &shapes, &polygons, &frame, &light, annotations)
}

/// The robot at each of `poses` (joint angles, and the time of the light),
/// every picture in the same frame, which fits them all: the frames of an
/// animation.
pub fn render_sequence(plan: &BodyPlan, poses: &[(Vec<f64>, f64)], episode: f64) -> Vec<Picture> {
    let camera = Camera::fixed();
    let annotations = Annotations::default();
    let scenes: Vec<(Vec<Obb>, Vec<Face>)> = poses
        .iter()
        .map(|(angles, _)| {
            let shapes = plan.shapes_at(angles);
            let polygons = scene(plan, &shapes, &camera, &annotations);
            (shapes, polygons)
        })
        .collect();
    let all: Vec<Face> = scenes.iter().flat_map(|(_, p)| p.iter().cloned()).collect();
    let frame = Frame::fit(&all, camera, 800, 800, 50.0);
    scenes
        .iter()
        .zip(poses)
        .map(|((shapes, polygons), (_, t))| {
            let light = plan.environment.light_position(*t, episode);
            draw(plan, shapes, polygons, &frame, &light, &annotations)
        })
        .collect()
}

/// The picture of a scene in `frame`: its faces, the sun, the numbers.
fn draw(
    plan: &BodyPlan,
    shapes: &[Obb],
    polygons: &[Face],
    frame: &Frame,
    light: &Point3<f64>,
    annotations: &Annotations,
) -> Picture {
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">",
        w = frame.width,
        h = frame.height
    );
    let _ = writeln!(
        svg,
        "<rect width=\"{}\" height=\"{}\" fill=\"{}\"/>",
        frame.width,
        frame.height,
        hex_colour(BACKGROUND)
    );
    for f in polygons {
        draw_face(&mut svg, f, frame);
    }
    let mut landmarks = Landmarks {
        panels: panel_landmarks(plan, shapes, frame),
        ..Landmarks::default()
    };
    (landmarks.sun, landmarks.sun_in_frame) = draw_sun(&mut svg, shapes, light, frame);
    if annotations.numbers {
        draw_numbers(&mut svg, plan, shapes, annotations, frame);
    }
    let _ = writeln!(svg, "</svg>");
    Picture {
        svg,
        width: frame.width,
        height: frame.height,
        landmarks,
    }
}

/// The faces to paint, in painting order: a floor patch around the robot
/// and its obstacles first, then the robot's boxes (those the annotations
/// show) and the obstacles, far to near.
fn scene(plan: &BodyPlan, shapes: &[Obb], camera: &Camera, annotations: &Annotations) -> Vec<Face> {
    let shown = |module: usize| annotations.upto.is_none_or(|n| module <= n);
    let obstacles = plan.environment.obstacles();
    let mut reach: f64 = 0.15;
    for c in shapes.iter().chain(&obstacles).flat_map(|o| o.corners()) {
        reach = reach.max(c.x.abs()).max(c.y.abs());
    }
    let floor = Obb::aligned([0.0, 0.0, -0.001], [reach + 0.05, reach + 0.05, 0.001]);
    let mut polygons: Vec<Face> = vec![];
    let mut add = |obb: &Obb, fill: [u8; 3], opacity: f64, panel: bool, outlined: bool| {
        let before = polygons.len();
        for (corners, normal) in faces(obb) {
            if normal.dot(&camera.forward) >= -1e-9 {
                continue; // turned away
            }
            // Whole boxes are ordered, by their centres: faces of one
            // convex box never overlap, and thin stacked boxes (a panel on
            // its plate) sort right, which face centroids do not.
            let depth = camera.project(&obb.centre()).2;
            let top = normal.dot(&(obb.pose.rotation * Vector3::z())) > 0.99;
            polygons.push(Face {
                depth,
                corners,
                fill: shade(fill, &normal),
                opacity,
                panel_grid: panel && top,
                outlined,
            });
        }
        polygons.len() - before
    };
    let floor_faces = add(&floor, [225, 225, 225], 1.0, false, false);
    for (shape, obb) in plan.shapes.iter().zip(shapes) {
        if !shown(shape.module) {
            continue;
        }
        let colour = if shape.is_panel {
            PANEL_COLOUR
        } else {
            plan.modules[shape.module].colour
        };
        let outlined = annotations.upto == Some(shape.module);
        let _ = add(obb, colour, 1.0, shape.is_panel, outlined);
    }
    for o in &obstacles {
        let _ = add(o, [150, 150, 150], 0.45, false, false);
    }
    // The floor is always painted first; then far to near (a stable sort
    // keeps each box's faces together).
    polygons[floor_faces..].sort_by(|a, b| b.depth.total_cmp(&a.depth));
    polygons
}

/// The picture's frame: what it is, and where the camera's view of the
/// scene lands in it.
struct Frame {
    camera: Camera,
    width: u32,
    height: u32,
    margin: f64,
    scale: f64,
    centre: (f64, f64),
}

impl Frame {
    /// The frame of `width` × `height` px that fits every face within `margin`.
    fn fit(polygons: &[Face], camera: Camera, width: u32, height: u32, margin: f64) -> Frame {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for c in polygons.iter().flat_map(|f| &f.corners) {
            let (x, y, _) = camera.project(c);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        let scale = ((width as f64 - 2.0 * margin) / (x1 - x0))
            .min((height as f64 - 2.0 * margin) / (y1 - y0));
        Frame {
            camera,
            width,
            height,
            margin,
            scale,
            centre: ((x0 + x1) / 2.0, (y0 + y1) / 2.0),
        }
    }

    /// Where a world point lands, px.
    fn to_px(&self, p: &Point3<f64>) -> (f64, f64) {
        let (x, y, _) = self.camera.project(p);
        (
            self.width as f64 / 2.0 + (x - self.centre.0) * self.scale,
            self.height as f64 / 2.0 - (y - self.centre.1) * self.scale,
        )
    }
}

/// One face, with a solar cell grid on a panel's top.
fn draw_face(svg: &mut String, f: &Face, frame: &Frame) {
    let points: Vec<String> = f
        .corners
        .iter()
        .map(|c| {
            let (x, y) = frame.to_px(c);
            format!("{x:.2},{y:.2}")
        })
        .collect();
    let (stroke, stroke_width) = if f.outlined {
        (hex_colour(NEW_MODULE), 3.0)
    } else {
        ("#2b2b2b".to_string(), 0.8)
    };
    let _ = writeln!(
        svg,
        "<polygon points=\"{}\" fill=\"{}\" fill-opacity=\"{}\" stroke=\"{stroke}\" stroke-width=\"{stroke_width}\" stroke-linejoin=\"round\"/>",
        points.join(" "),
        hex_colour(f.fill),
        f.opacity
    );
    if f.panel_grid {
        // Cell lines at thirds and quarters: a solar panel at a glance.
        let [a, b, c, d] = f.corners;
        let lerp = |p: &Point3<f64>, q: &Point3<f64>, t: f64| p + (q - p) * t;
        let quarters = [0.25, 0.5, 0.75].map(|t| (lerp(&a, &b, t), lerp(&d, &c, t)));
        let thirds = [1.0 / 3.0, 2.0 / 3.0].map(|t| (lerp(&a, &d, t), lerp(&b, &c, t)));
        for (p, q) in quarters.iter().chain(&thirds) {
            let (p, q) = (frame.to_px(p), frame.to_px(q));
            let _ = writeln!(
                svg,
                "<line x1=\"{:.2}\" y1=\"{:.2}\" x2=\"{:.2}\" y2=\"{:.2}\" stroke=\"#8fa6c9\" stroke-width=\"0.7\"/>",
                p.0, p.1, q.0, q.1
            );
        }
    }
}

/// Per panel box, the pixel of its top face's centre, if that face is drawn.
fn panel_landmarks(plan: &BodyPlan, shapes: &[Obb], frame: &Frame) -> Vec<Option<(f64, f64)>> {
    plan.shapes
        .iter()
        .zip(shapes)
        .filter(|(shape, _)| shape.is_panel)
        .map(|(_, obb)| {
            let up = obb.pose.rotation * Vector3::z();
            let top = obb.pose * Point3::new(0.0, 0.0, obb.half_extents.z);
            let visible = up.dot(&frame.camera.forward) < -1e-9;
            visible.then(|| frame.to_px(&top))
        })
        .collect()
}

/// The sun at `light`, or, when that is outside the frame, at the frame's
/// edge in its direction; a dashed line from the robot's top toward it.
/// Returns where it was drawn and whether that is where it is.
fn draw_sun(
    svg: &mut String,
    shapes: &[Obb],
    light: &Point3<f64>,
    frame: &Frame,
) -> ((f64, f64), bool) {
    let (width, height, margin) = (frame.width as f64, frame.height as f64, frame.margin);
    let (sx, sy) = frame.to_px(light);
    let inside = margin / 2.0 <= sx
        && sx <= width - margin / 2.0
        && margin / 2.0 <= sy
        && sy <= height - margin / 2.0;
    let top_of_robot = shapes
        .iter()
        .flat_map(|s| s.corners())
        .max_by(|a, b| a.z.total_cmp(&b.z))
        .unwrap_or(Point3::origin());
    let from = frame.to_px(&top_of_robot);
    let sun = if inside {
        (sx, sy)
    } else {
        // Walk from the robot toward the light until the frame's edge.
        let (dx, dy) = (sx - from.0, sy - from.1);
        let length = (dx * dx + dy * dy).sqrt().max(1e-9);
        let (ux, uy) = (dx / length, dy / length);
        let edge = 28.0;
        let mut t: f64 = f64::MAX;
        for (u, p, lo, hi) in [
            (ux, from.0, edge, width - edge),
            (uy, from.1, edge, height - edge),
        ] {
            if u > 1e-12 {
                t = t.min((hi - p) / u);
            } else if u < -1e-12 {
                t = t.min((lo - p) / u);
            }
        }
        let t = if t.is_finite() { t.max(0.0) } else { 0.0 };
        (from.0 + ux * t, from.1 + uy * t)
    };
    let colour = hex_colour(SUN_COLOUR);
    let _ = writeln!(
        svg,
        "<line x1=\"{:.2}\" y1=\"{:.2}\" x2=\"{:.2}\" y2=\"{:.2}\" stroke=\"{colour}\" stroke-width=\"2\" stroke-dasharray=\"6 5\"/>",
        from.0, from.1, sun.0, sun.1
    );
    for k in 0..8 {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        let _ = writeln!(
            svg,
            "<line x1=\"{:.2}\" y1=\"{:.2}\" x2=\"{:.2}\" y2=\"{:.2}\" stroke=\"{colour}\" stroke-width=\"3\"/>",
            sun.0 + 17.0 * a.cos(),
            sun.1 + 17.0 * a.sin(),
            sun.0 + 25.0 * a.cos(),
            sun.1 + 25.0 * a.sin()
        );
    }
    let _ = writeln!(
        svg,
        "<circle cx=\"{:.2}\" cy=\"{:.2}\" r=\"13\" fill=\"{colour}\"/>",
        sun.0, sun.1
    );
    (sun, inside)
}

/// Each shown module's number at the mean of its boxes' centres.
fn draw_numbers(
    svg: &mut String,
    plan: &BodyPlan,
    shapes: &[Obb],
    annotations: &Annotations,
    frame: &Frame,
) {
    let shown = |module: usize| annotations.upto.is_none_or(|n| module <= n);
    for module in plan.modules.iter().filter(|m| shown(m.id)) {
        let centres: Vec<Point3<f64>> = plan
            .shapes
            .iter()
            .zip(shapes)
            .filter(|(s, _)| s.module == module.id)
            .map(|(_, obb)| obb.centre())
            .collect();
        if centres.is_empty() {
            continue;
        }
        let mean = centres.iter().map(|c| c.coords).sum::<Vector3<f64>>() / centres.len() as f64;
        let (x, y) = frame.to_px(&Point3::from(mean));
        let ring = if annotations.upto == Some(module.id) {
            hex_colour(NEW_MODULE)
        } else {
            "#2b2b2b".to_string()
        };
        let _ = writeln!(
            svg,
            "<circle cx=\"{x:.2}\" cy=\"{y:.2}\" r=\"12\" fill=\"white\" fill-opacity=\"0.9\" stroke=\"{ring}\" stroke-width=\"2\"/><text x=\"{x:.2}\" y=\"{:.2}\" font-family=\"sans-serif\" font-size=\"14\" font-weight=\"bold\" text-anchor=\"middle\" fill=\"#111\">{}</text>",
            y + 5.0,
            module.id
        );
    }
}

/// Rasterises a picture.
pub fn raster(picture: &Picture) -> anyhow::Result<resvg::tiny_skia::Pixmap> {
    super::png::Rasteriser::plain().pixmap(&picture.svg)
}

/// Rasterises a picture to PNG bytes.
pub fn png(picture: &Picture) -> anyhow::Result<Vec<u8>> {
    super::png::Rasteriser::plain().png(&picture.svg)
}

/// A face's mark on a diagram: its label, the face centre, the tip of its
/// reference arrow, and where the label goes.
type Mark = (String, Point3<f64>, Point3<f64>, Point3<f64>);

/// A diagram of one module kind for the build sheet, in the module's own
/// frame (as it sits on a face pointing up): its boxes, and on each female
/// face its number and name and an arrow along the face's reference
/// direction (where a child's own arrow points at 0°); the mounting face
/// (the module frame's origin, where it meets its parent) marked M with the
/// module's own arrow. A child turned k·90° has its arrow turned k·90°
/// counter-clockwise from the face's, seen from outside the face. Long
/// because the diagram is drawn in one pass, box by box and face by face,
/// in the module's own frame.
pub fn face_diagram(kind: pulvinus_common::ModuleKind) -> String {
    let spec = kind.spec();
    let camera = Camera::fixed();
    let (width, height, margin) = (520.0, 420.0, 70.0);
    let mut polygons: Vec<([Point3<f64>; 4], [u8; 3], f64)> = vec![];
    for shape in &spec.shapes {
        let colour = if shape.is_panel {
            PANEL_COLOUR
        } else if shape.part == pulvinus_common::catalogue::Part::Bracket
            || shape.name == "pedestal"
        {
            // The parts the model adds (the build sheet's "make these").
            [196, 168, 120]
        } else {
            [205, 205, 205]
        };
        for (corners, normal) in faces(&shape.local) {
            if normal.dot(&camera.forward) < -1e-9 {
                let depth = camera.project(&shape.local.centre()).2;
                polygons.push((corners, shade(colour, &normal), depth));
            }
        }
    }
    polygons.sort_by(|a, b| b.2.total_cmp(&a.2));
    // Marks: each face's centre, arrow tip and label position.
    let size = spec
        .shapes
        .iter()
        .map(|s| s.local.half_extents.norm())
        .fold(0.0, f64::max);
    let arrow = 0.45 * size;
    let mut marks: Vec<Mark> = spec
        .faces
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let at = Point3::from(f.frame.translation.vector);
            let x = f.frame.rotation * Vector3::x();
            let n = f.frame.rotation * Vector3::z();
            (
                format!("{i} {}", f.name),
                at,
                at + x * arrow,
                at + n * (0.6 * size),
            )
        })
        .collect();
    if kind != pulvinus_common::ModuleKind::Base {
        let at = Point3::origin();
        marks.push((
            "M".to_string(),
            at,
            at + Vector3::x() * arrow,
            at - Vector3::z() * (0.35 * size),
        ));
    }
    let mut points: Vec<Point3<f64>> = polygons.iter().flat_map(|p| p.0).collect();
    for (_, a, b, c) in &marks {
        points.extend([*a, *b, *c]);
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &points {
        let (x, y, _) = camera.project(p);
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let scale = ((width - 2.0 * margin) / (x1 - x0)).min((height - 2.0 * margin) / (y1 - y0));
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let to_px = |p: &Point3<f64>| {
        let (x, y, _) = camera.project(p);
        (
            width / 2.0 + (x - cx) * scale,
            height / 2.0 - (y - cy) * scale,
        )
    };
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" viewBox=\"0 0 {width} {height}\">\n<defs><marker id=\"tip\" viewBox=\"0 0 10 10\" refX=\"9\" refY=\"5\" markerWidth=\"7\" markerHeight=\"7\" orient=\"auto\"><path d=\"M0,0 L10,5 L0,10 z\" fill=\"#c0392b\"/></marker></defs>\n<rect width=\"{width}\" height=\"{height}\" fill=\"white\"/>\n<text x=\"12\" y=\"24\" font-family=\"sans-serif\" font-size=\"17\" font-weight=\"bold\">{kind}: faces and reference arrows</text>"
    );
    for (corners, fill, _) in &polygons {
        let pts: Vec<String> = corners
            .iter()
            .map(|c| {
                let (x, y) = to_px(c);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let _ = writeln!(
            svg,
            "<polygon points=\"{}\" fill=\"{}\" fill-opacity=\"0.75\" stroke=\"#333\" stroke-width=\"0.8\"/>",
            pts.join(" "),
            hex_colour(*fill)
        );
    }
    for (label, at, tip, text) in &marks {
        let (a, b, t) = (to_px(at), to_px(tip), to_px(text));
        let colour = if label == "M" { "#1f6fb2" } else { "#c0392b" };
        let _ = writeln!(
            svg,
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\" stroke-width=\"2.5\" marker-end=\"url(#tip)\"/>\n<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"4\" fill=\"{colour}\"/>\n<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\" stroke-width=\"0.8\" stroke-dasharray=\"3 3\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"14\" font-weight=\"bold\" text-anchor=\"middle\" fill=\"{colour}\" stroke=\"white\" stroke-width=\"3\" paint-order=\"stroke\">{label}</text>",
            a.0,
            a.1,
            b.0,
            b.1,
            a.0,
            a.1,
            a.0,
            a.1,
            t.0,
            t.1,
            t.0,
            t.1 + 5.0
        );
    }
    let _ = writeln!(
        svg,
        "<text x=\"12\" y=\"{:.0}\" font-family=\"sans-serif\" font-size=\"12\" fill=\"#333\">Red: female faces (number, name) and the arrow a child lines up with at 0°.</text>\n<text x=\"12\" y=\"{:.0}\" font-family=\"sans-serif\" font-size=\"12\" fill=\"#333\">Blue M: this module's mounting face and its own arrow. Tan: parts the model adds.</text>\n</svg>",
        height - 30.0,
        height - 12.0
    );
    svg
}

#[cfg(test)]
mod tests {
    use super::*;
    use pulvinus_common::catalogue::{Caps, ModuleKind};
    use pulvinus_common::genome::{Genome, Rule, State};
    use pulvinus_common::{Environment, develop};

    fn plan(states: &[(ModuleKind, Vec<(u32, u32)>)], env: Environment) -> BodyPlan {
        let genome = Genome {
            states: states
                .iter()
                .map(|(module, rules)| State {
                    module: *module,
                    rules: rules
                        .iter()
                        .map(|&(face, child)| Rule {
                            face,
                            child,
                            orientation: 0,
                        })
                        .collect(),
                    controller: None,
                })
                .collect(),
        };
        develop(&genome, env, &Caps::inventory()).unwrap()
    }

    fn pixel(p: &resvg::tiny_skia::Pixmap, (x, y): (f64, f64)) -> [u8; 3] {
        let c = p.pixel(x.round() as u32, y.round() as u32).unwrap();
        [c.red(), c.green(), c.blue()]
    }

    #[test]
    fn the_picture_shows_the_panel_the_sun_and_nothing_else_at_the_corners() {
        let robot = plan(
            &[
                (ModuleKind::Base, vec![(1, 1)]),
                (ModuleKind::Solar, vec![]),
            ],
            Environment::Stationary,
        );
        let picture = render(&robot, &[], 2.5, 5.0);
        let image = raster(&picture).unwrap();
        // The panel's top face, seen from above: its dark blue.
        let at = picture.landmarks.panels[0].expect("the panel faces the camera");
        let [r, g, b] = pixel(&image, at);
        assert!(
            b > r + 30 && b > g + 20 && r < 90,
            "panel pixel {:?}",
            [r, g, b]
        );
        // The sun, 1 m above the base, is yellow wherever it was drawn.
        assert_eq!(pixel(&image, picture.landmarks.sun), SUN_COLOUR);
        // Corners are background.
        assert_eq!(pixel(&image, (3.0, 3.0)), BACKGROUND);
        assert_eq!(pixel(&image, (796.0, 796.0)), BACKGROUND);
        // The PNG decodes to the same picture.
        let bytes = png(&picture).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let decoded = resvg::tiny_skia::Pixmap::decode_png(&bytes).unwrap();
        assert_eq!(decoded.data(), image.data());
    }

    #[test]
    fn modules_take_their_state_colour_and_obstacles_are_drawn() {
        // A cube (state 1) on the base in the blocked environment: the
        // plate above is translucent grey over the cube's colour.
        let robot = plan(
            &[(ModuleKind::Base, vec![(1, 1)]), (ModuleKind::Cube, vec![])],
            Environment::Blocked,
        );
        let picture = render(&robot, &[], 2.5, 5.0);
        assert!(picture.svg.contains("fill-opacity=\"0.45\""), "the plate");
        let colour = robot.modules[1].colour;
        // Some drawn face of the cube carries its colour, shaded.
        let shaded_faces: Vec<[u8; 3]> =
            faces(&robot.shapes_at(&[])[robot.shapes.iter().position(|s| s.module == 1).unwrap()])
                .iter()
                .map(|(_, n)| shade(colour, n))
                .collect();
        assert!(
            shaded_faces.iter().any(|c| picture
                .svg
                .contains(&format!("fill=\"{}\"", hex_colour(*c)))),
            "cube colour {colour:?} drawn"
        );
    }
}
