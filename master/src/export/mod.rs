//! Body-plan exports: what a developed robot looks like outside the
//! simulator.
//! - [`render`]: pictures of robots (SVG); [`png`]: SVG to PNG;
//! - [`urdf`]: the robot as URDF for ROS tools;
//! - [`build_sheet`]: the parts list and assembly steps for the lab;
//! - [`animate`]: a simulated episode as an HTML page or a GIF.

pub mod animate;
pub mod build_sheet;
pub mod png;
pub mod render;
pub mod urdf;

/// `#rrggbb` of a colour, as SVG, HTML and Markdown write it.
pub(crate) fn hex_colour([r, g, b]: [u8; 3]) -> String {
    format!("#{r:02x}{g:02x}{b:02x}")
}

/// Text made safe inside SVG and HTML.
pub(crate) fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// For the exports' tests: a flower on the base's top site, its petals
/// opening fully.
#[cfg(test)]
fn flower_on_base() -> pulvinus_common::BodyPlan {
    pulvinus_common::develop(
        &pulvinus_common::Genome::flower_on_base(1.0),
        pulvinus_common::Environment::Stationary,
        &pulvinus_common::Caps::inventory(),
    )
    .unwrap()
}
