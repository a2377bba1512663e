//! Figures: plotters draws each one once, as SVG; it is written as such or
//! rasterised to PNG by resvg. (plotters' own bitmap text drops each
//! glyph's left side bearing, so "cl" reads as "d"; resvg lays the SVG's
//! text out with the same embedded DejaVu Sans.)

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::{DrawingArea, IntoDrawingArea, SVGBackend};
use plotters::style::{register_font, FontStyle};
use resvg::{tiny_skia, usvg};
use std::path::Path;

/// What a figure is drawn on.
pub type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Registers DejaVu Sans, which ships inside the binary (the `dejavu`
/// crate), with plotters: no system font needed.
fn load_font() -> Result<()> {
    register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular()).map_err(|_| anyhow::anyhow!("the embedded DejaVu Sans font does not load"))
}

/// Draws a `size` figure with `draw` into `out`: SVG or PNG, by its
/// extension.
pub fn save(out: &Path, size: (u32, u32), draw: impl FnOnce(&Area<'_>) -> Result<()>) -> Result<()> {
    load_font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw(&root)?;
        root.present().context("finish the SVG")?;
    }
    let ext = out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let bytes = match ext.as_deref() {
        Some("svg") => svg.into_bytes(),
        Some("png") => png_of(&svg, size)?,
        _ => anyhow::bail!("{}: a figure is written as .png or .svg", out.display()),
    };
    std::fs::write(out, bytes).with_context(|| format!("write {}", out.display()))
}

/// The SVG `svg`, `size` pixels, on white, as PNG bytes.
fn png_of(svg: &str, (w, h): (u32, u32)) -> Result<Vec<u8>> {
    let resolvers = usvg::Resolvers { font: &Dejavu, ..Default::default() };
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default(), &resolvers).context("parse the drawn SVG")?;
    let mut pixmap = tiny_skia::Pixmap::new(w, h).with_context(|| format!("a {w}x{h} pixmap"))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(&tree, tiny_skia::Transform::identity(), &mut pixmap.as_mut());
    pixmap.encode_png().context("encode the PNG")
}

/// Every text in DejaVu Sans, the one face there is.
struct Dejavu;

impl usvg::FontResolver for Dejavu {
    fn select_font(&self, _: &usvg::Font) -> Option<usvg::FontKey> {
        Some(usvg::FontKey(0))
    }

    fn select_fallback(&self, _: char, _: &usvg::Font, _: &[usvg::FontKey]) -> Option<usvg::FontKey> {
        None
    }

    fn load(&self, key: usvg::FontKey) -> Option<usvg::FontData> {
        (key.0 == 0).then(|| usvg::FontData::new(dejavu::sans::regular(), 0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::prelude::*;

    /// The columns of the PNG `png` that hold a dark pixel.
    fn inked_columns(png: &[u8]) -> Vec<u32> {
        let img = image::load_from_memory(png).unwrap().to_luma8();
        (0..img.width()).filter(|&x| (0..img.height()).any(|y| img.get_pixel(x, y).0[0] < 128)).collect()
    }

    #[test]
    fn png_text_keeps_each_glyphs_side_bearings() {
        // DejaVu Sans's "l" has a left side bearing of 193/2048 em, ~2.1 px
        // here: drawn at x = 10, its ink starts at column 12, not at 10 (as
        // plotters' bitmap text drew it, so that "cl" read as "d").
        let dir = std::env::temp_dir().join(format!("tcl-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let l = |root: &Area<'_>| -> Result<()> {
            root.fill(&WHITE)?;
            root.draw(&Text::new("l", (10, 10), ("sans-serif", 28)))?;
            Ok(())
        };
        save(&dir.join("l.png"), (40, 40), l).unwrap();
        let cols = inked_columns(&std::fs::read(dir.join("l.png")).unwrap());
        assert!(cols.first().is_some_and(|&c| (11..=13).contains(&c)), "inked columns {cols:?}");
        save(&dir.join("l.svg"), (40, 40), l).unwrap();
        assert!(std::fs::read_to_string(dir.join("l.svg")).unwrap().lines().any(|t| t.trim() == "l"), "the SVG keeps its text as text");
        assert!(format!("{:#}", save(&dir.join("l.jpg"), (40, 40), l).unwrap_err()).contains(".png or .svg"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
