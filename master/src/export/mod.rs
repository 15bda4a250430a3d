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
