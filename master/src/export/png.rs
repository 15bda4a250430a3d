//! SVG to pixels through resvg: the one rasteriser of robot pictures and
//! report figures alike.

use anyhow::{Context, Result};
use resvg::{tiny_skia, usvg};

/// Turns SVG text into images. Figures with text need the system's fonts,
/// loaded once per rasteriser (it takes a while); robot pictures need none.
pub struct Rasteriser {
    options: usvg::Options<'static>,
}

impl Rasteriser {
    /// A rasteriser without fonts: text in the SVG is not drawn.
    pub fn plain() -> Self {
        Rasteriser {
            options: usvg::Options::default(),
        }
    }

    /// A rasteriser that draws text in the system's fonts.
    pub fn with_system_fonts() -> Self {
        let mut options = usvg::Options::default();
        options.fontdb_mut().load_system_fonts();
        Rasteriser { options }
    }

    /// The image, at the size the SVG declares.
    pub fn pixmap(&self, svg: &str) -> Result<tiny_skia::Pixmap> {
        let tree = usvg::Tree::from_str(svg, &self.options).context("parsing the SVG")?;
        let size = tree.size().to_int_size();
        let mut pixmap =
            tiny_skia::Pixmap::new(size.width(), size.height()).with_context(|| {
                format!("cannot allocate a {}×{} image", size.width(), size.height())
            })?;
        resvg::render(&tree, tiny_skia::Transform::default(), &mut pixmap.as_mut());
        Ok(pixmap)
    }

    /// The image scaled by `scale` (0.5: half the size the SVG declares).
    pub fn pixmap_scaled(&self, svg: &str, scale: f32) -> Result<tiny_skia::Pixmap> {
        let tree = usvg::Tree::from_str(svg, &self.options).context("parsing the SVG")?;
        let size = tree
            .size()
            .to_int_size()
            .scale_by(scale)
            .context("scaling the image")?;
        let mut pixmap =
            tiny_skia::Pixmap::new(size.width(), size.height()).with_context(|| {
                format!("cannot allocate a {}×{} image", size.width(), size.height())
            })?;
        resvg::render(
            &tree,
            tiny_skia::Transform::from_scale(scale, scale),
            &mut pixmap.as_mut(),
        );
        Ok(pixmap)
    }

    /// The image as PNG bytes.
    pub fn png(&self, svg: &str) -> Result<Vec<u8>> {
        Ok(self.pixmap(svg)?.encode_png()?)
    }
}
