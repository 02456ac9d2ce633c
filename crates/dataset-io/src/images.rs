//! Decoding dataset images into the pixel formats the pipeline uses.

use std::path::Path;

use image::{DynamicImage, ImageBuffer, Luma};

use crate::{Error, Result};

/// An 8-bit grayscale image, row-major, `width × height` bytes.
pub type GrayImage = image::GrayImage;

/// A 16-bit depth image as stored by TUM RGB-D (value / `DepthMapFactor` = metres; 0 = no depth).
pub type DepthImage = ImageBuffer<Luma<u16>, Vec<u16>>;

fn decode(path: &Path) -> Result<DynamicImage> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    if reader.format().is_none() {
        return Err(Error::image(path, "not an image in a supported format (PNG)"));
    }
    let image = reader.decode().map_err(|e| Error::image(path, format!("cannot decode: {e}")))?;
    if image.width() == 0 || image.height() == 0 {
        return Err(Error::image(path, "the image is empty (0 pixels)"));
    }
    Ok(image)
}

fn check_size(path: &Path, got: (u32, u32), expected: Option<(u32, u32)>) -> Result<()> {
    match expected {
        Some(e) if e != got => Err(Error::image(
            path,
            format!("image is {}×{}, the sequence's images are {}×{}", got.0, got.1, e.0, e.1),
        )),
        _ => Ok(()),
    }
}

/// OpenCV's fixed-point RGB→gray (`cvtColor(..., RGB2GRAY)` on 8-bit: weights 0.299, 0.587, 0.114
/// in 14-bit fixed point, rounded), so colour datasets give the gray levels ORB-SLAM2 sees.
pub fn gray_from_rgb(r: u8, g: u8, b: u8) -> u8 {
    ((u32::from(r) * 4899 + u32::from(g) * 9617 + u32::from(b) * 1868 + (1 << 13)) >> 14) as u8
}

/// Loads an 8-bit gray image (colour images are converted with [`gray_from_rgb`]); 16-bit images are
/// refused. With `expected`, an image of another `(width, height)` is an error.
pub fn load_gray(path: &Path, expected: Option<(u32, u32)>) -> Result<GrayImage> {
    let image = decode(path)?;
    check_size(path, (image.width(), image.height()), expected)?;
    match image {
        DynamicImage::ImageLuma8(gray) => Ok(gray),
        DynamicImage::ImageRgb8(rgb) => Ok(GrayImage::from_fn(rgb.width(), rgb.height(), |x, y| {
            let [r, g, b] = rgb.get_pixel(x, y).0;
            Luma([gray_from_rgb(r, g, b)])
        })),
        DynamicImage::ImageRgba8(rgba) => Ok(GrayImage::from_fn(rgba.width(), rgba.height(), |x, y| {
            let [r, g, b, _] = rgba.get_pixel(x, y).0;
            Luma([gray_from_rgb(r, g, b)])
        })),
        other => Err(Error::image(
            path,
            format!("expected an 8-bit gray or colour image, found {:?}", other.color()),
        )),
    }
}

/// Loads a 16-bit single-channel depth image; any other pixel format is refused.
pub fn load_depth(path: &Path, expected: Option<(u32, u32)>) -> Result<DepthImage> {
    let image = decode(path)?;
    check_size(path, (image.width(), image.height()), expected)?;
    match image {
        DynamicImage::ImageLuma16(depth) => Ok(depth),
        other => Err(Error::image(path, format!("expected a 16-bit depth image, found {:?}", other.color()))),
    }
}

/// The `(width, height)` of an image, read from its header only.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    reader.into_dimensions().map_err(|e| Error::image(path, format!("cannot read the header: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gray_conversion_matches_opencv_rounding() {
        assert_eq!(gray_from_rgb(255, 255, 255), 255);
        assert_eq!(gray_from_rgb(0, 0, 0), 0);
        // OpenCV: cvtColor([[[255, 0, 0]]], RGB2GRAY) = 76, pure green = 150, pure blue = 29.
        assert_eq!(gray_from_rgb(255, 0, 0), 76);
        assert_eq!(gray_from_rgb(0, 255, 0), 150);
        assert_eq!(gray_from_rgb(0, 0, 255), 29);
    }

    #[test]
    fn wrong_inputs_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let gray = dir.path().join("g.png");
        GrayImage::new(8, 4).save(&gray).unwrap();
        assert_eq!(load_gray(&gray, Some((8, 4))).unwrap().dimensions(), (8, 4));
        assert_eq!(image_size(&gray).unwrap(), (8, 4));
        let message = load_gray(&gray, Some((9, 4))).unwrap_err().to_string();
        assert!(message.contains("g.png") && message.contains("8×4"), "{message}");

        let deep = dir.path().join("d.png");
        DepthImage::new(8, 4).save(&deep).unwrap();
        assert!(load_gray(&deep, None).unwrap_err().to_string().contains("8-bit"));
        assert!(load_depth(&deep, None).is_ok());
        assert!(load_depth(&gray, None).unwrap_err().to_string().contains("16-bit"));

        let corrupt = dir.path().join("c.png");
        let mut bytes = std::fs::read(&gray).unwrap();
        bytes.truncate(bytes.len() / 2);
        std::fs::write(&corrupt, bytes).unwrap();
        assert!(load_gray(&corrupt, None).unwrap_err().to_string().contains("c.png"));

        let text = dir.path().join("t.png");
        std::fs::write(&text, "not an image").unwrap();
        let message = load_gray(&text, None).unwrap_err().to_string();
        assert!(message.contains("t.png") && message.contains("cannot decode"), "{message}");
        assert!(
            load_gray(&dir.path().join("missing.png"), None).unwrap_err().to_string().contains("missing.png")
        );
    }
}
