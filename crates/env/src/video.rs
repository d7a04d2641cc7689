//! Writing frames: animated GIFs, PNG images, and strips of frames side by side.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use crate::EnvError;

fn io(path: &Path, e: std::io::Error) -> EnvError {
    EnvError::Io(path.display().to_string(), e)
}

/// Writes RGB frames (`width·height·3` bytes each) as a looping GIF, `delay_cs` hundredths of a
/// second per frame.
pub fn write_gif(
    path: &Path,
    frames: &[Vec<u8>],
    width: u32,
    height: u32,
    delay_cs: u16,
) -> Result<(), EnvError> {
    let file = File::create(path).map_err(|e| io(path, e))?;
    let (w, h) = (width as u16, height as u16);
    let mut enc = gif::Encoder::new(BufWriter::new(file), w, h, &[])
        .map_err(|e| EnvError::Io(path.display().to_string(), std::io::Error::other(e)))?;
    enc.set_repeat(gif::Repeat::Infinite)
        .map_err(|e| EnvError::Io(path.display().to_string(), std::io::Error::other(e)))?;
    for f in frames {
        let mut frame = gif::Frame::from_rgb_speed(w, h, f, 10);
        frame.delay = delay_cs;
        enc.write_frame(&frame)
            .map_err(|e| EnvError::Io(path.display().to_string(), std::io::Error::other(e)))?;
    }
    Ok(())
}

/// Writes one RGB image as PNG.
pub fn write_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<(), EnvError> {
    let file = File::create(path).map_err(|e| io(path, e))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc
        .write_header()
        .map_err(|e| EnvError::Io(path.display().to_string(), std::io::Error::other(e)))?;
    w.write_image_data(rgb)
        .map_err(|e| EnvError::Io(path.display().to_string(), std::io::Error::other(e)))
}

/// Places equally sized RGB panels side by side with a `gap`-pixel white separator.
pub fn strip(panels: &[Vec<u8>], width: u32, height: u32, gap: u32) -> (Vec<u8>, u32) {
    let n = panels.len() as u32;
    let total_w = n * width + n.saturating_sub(1) * gap;
    let mut out = vec![255u8; (total_w * height * 3) as usize];
    for (k, p) in panels.iter().enumerate() {
        let x0 = k as u32 * (width + gap);
        for y in 0..height {
            let src = &p[(y * width * 3) as usize..((y + 1) * width * 3) as usize];
            let d = ((y * total_w + x0) * 3) as usize;
            out[d..d + src.len()].copy_from_slice(src);
        }
    }
    (out, total_w)
}
