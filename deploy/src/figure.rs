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

/// Draws a `size` figure with `draw` into `out`: SVG where its name ends
/// in `.svg`, else PNG.
pub fn save(out: &Path, size: (u32, u32), draw: impl FnOnce(&Area<'_>) -> Result<()>) -> Result<()> {
    load_font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw(&root)?;
        root.present().context("finish the SVG")?;
    }
    let bytes = if out.extension().is_some_and(|e| e.eq_ignore_ascii_case("svg")) { svg.into_bytes() } else { png_of(&svg, size)? };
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
        // "cl" drawn with its side bearings leaves a blank column between
        // the two glyphs; without them "l" overlaps "c" (reads as "d").
        let dir = std::env::temp_dir().join(format!("tcl-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("cl.png");
        save(&out, (60, 40), |root| {
            root.fill(&WHITE)?;
            root.draw(&Text::new("cl", (10, 10), ("sans-serif", 28)))?;
            Ok(())
        })
        .unwrap();
        let cols = inked_columns(&std::fs::read(&out).unwrap());
        let gaps = cols.windows(2).filter(|w| w[1] > w[0] + 1).count();
        assert!(!cols.is_empty() && gaps >= 1, "no gap between c and l: inked columns {cols:?}");
        save(&dir.join("cl.svg"), (60, 40), |root| Ok(root.draw(&Text::new("cl", (10, 10), ("sans-serif", 28)))?)).unwrap();
        assert!(std::fs::read_to_string(dir.join("cl.svg")).unwrap().lines().any(|l| l.trim() == "cl"), "the SVG keeps its text as text");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
