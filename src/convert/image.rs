//! `sensor_msgs/Image` and `CompressedImage` → grey [`GrayImage`], depth images → [`DepthImage`].

use crate::core::frame::{DepthImage, GrayImage};
use crate::msgs::sensor_msgs::{CompressedImage, Image};
use crate::msgs::Header;

/// Images with more pixels than this are refused before any allocation (64 Mpx).
pub const MAX_PIXELS: u64 = 64 * 1024 * 1024;

/// Why an image message could not be decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    /// Width or height is zero.
    #[error("image is {width}x{height}: it has no pixels")]
    Empty {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// More pixels than [`MAX_PIXELS`].
    #[error("image claims {width}x{height} pixels, more than the {MAX_PIXELS} allowed")]
    TooLarge {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// An encoding this decoder does not read.
    #[error("unsupported encoding '{0}' (supported: mono8, mono16, rgb8, bgr8, rgba8, bgra8, yuv422/uyvy, yuv422_yuy2/yuyv; depth: 16UC1, mono16, 32FC1)")]
    UnsupportedEncoding(String),
    /// `step` is shorter than a row.
    #[error("step {step} is smaller than width {width} x {bytes_per_pixel} bytes per pixel")]
    StepTooSmall {
        /// Row stride claimed.
        step: u32,
        /// Width.
        width: u32,
        /// Bytes per pixel of the encoding.
        bytes_per_pixel: u32,
    },
    /// Fewer bytes than `step * height`.
    #[error("data has {actual} bytes, step x height needs {expected}")]
    DataTooShort {
        /// Bytes needed.
        expected: u64,
        /// Bytes present.
        actual: usize,
    },
    /// A packed-YUV image with an odd width.
    #[error("yuv422 image width {0} is odd")]
    OddYuvWidth(u32),
    /// The compressed image does not decode.
    #[error("compressed image ('{format}') does not decode: {reason}")]
    Compressed {
        /// The message's format field.
        format: String,
        /// Decoder's message.
        reason: String,
    },
}

/// Pixel layouts of colour/grey encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    Mono8,
    Mono16,
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
    Uyvy,
    Yuyv,
}

impl Layout {
    fn parse(encoding: &str) -> Option<Layout> {
        Some(match encoding.to_ascii_lowercase().as_str() {
            "mono8" | "8uc1" => Layout::Mono8,
            "mono16" | "16uc1" => Layout::Mono16,
            "rgb8" | "8uc3" => Layout::Rgb8,
            "bgr8" => Layout::Bgr8,
            "rgba8" | "8uc4" => Layout::Rgba8,
            "bgra8" => Layout::Bgra8,
            "yuv422" | "uyvy" => Layout::Uyvy,
            "yuv422_yuy2" | "yuyv" => Layout::Yuyv,
            _ => return None,
        })
    }

    fn bytes_per_pixel(self) -> u32 {
        match self {
            Layout::Mono8 => 1,
            Layout::Mono16 | Layout::Uyvy | Layout::Yuyv => 2,
            Layout::Rgb8 | Layout::Bgr8 => 3,
            Layout::Rgba8 | Layout::Bgra8 => 4,
        }
    }
}

/// ITU-R BT.601 luma from 8-bit R, G, B, in integer arithmetic.
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

/// Validates size, step and length; returns the rows as slices of `width * bpp` bytes.
fn rows<'a>(msg: &'a Image, bytes_per_pixel: u32) -> Result<impl Iterator<Item = &'a [u8]> + 'a, ImageError> {
    let (width, height) = (msg.width, msg.height);
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { width, height });
    }
    if width as u64 * height as u64 > MAX_PIXELS {
        return Err(ImageError::TooLarge { width, height });
    }
    let row_bytes = width as u64 * bytes_per_pixel as u64;
    if (msg.step as u64) < row_bytes {
        return Err(ImageError::StepTooSmall { step: msg.step, width, bytes_per_pixel });
    }
    // The last row needs only its pixels, not the full stride.
    let expected = msg.step as u64 * (height as u64 - 1) + row_bytes;
    if (msg.data.len() as u64) < expected {
        return Err(ImageError::DataTooShort { expected: msg.step as u64 * height as u64, actual: msg.data.len() });
    }
    let step = msg.step as usize;
    let row_bytes = row_bytes as usize;
    Ok((0..height as usize).map(move |y| &msg.data[y * step..y * step + row_bytes]))
}

/// A `mono8` Image message of `image` (the inverse of [`decode_image`] for grey frames).
pub fn mono8_image(header: Header, image: GrayImage) -> Image {
    Image {
        header,
        height: image.height,
        width: image.width,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: image.width,
        data: image.pixels,
    }
}

/// Decodes an uncompressed image to grey.
pub fn decode_image(msg: &Image) -> Result<GrayImage, ImageError> {
    let layout = Layout::parse(&msg.encoding).ok_or_else(|| ImageError::UnsupportedEncoding(msg.encoding.clone()))?;
    if matches!(layout, Layout::Uyvy | Layout::Yuyv) && msg.width % 2 == 1 {
        return Err(ImageError::OddYuvWidth(msg.width));
    }
    let big_endian = msg.is_bigendian != 0;
    // Sizes are checked against the data before anything is allocated from them.
    let rows = rows(msg, layout.bytes_per_pixel())?;
    let mut pixels = Vec::with_capacity(msg.width as usize * msg.height as usize);
    for row in rows {
        match layout {
            Layout::Mono8 => pixels.extend_from_slice(row),
            Layout::Mono16 => pixels.extend(row.chunks_exact(2).map(|p| if big_endian { p[0] } else { p[1] })),
            Layout::Rgb8 => pixels.extend(row.chunks_exact(3).map(|p| luma(p[0], p[1], p[2]))),
            Layout::Bgr8 => pixels.extend(row.chunks_exact(3).map(|p| luma(p[2], p[1], p[0]))),
            Layout::Rgba8 => pixels.extend(row.chunks_exact(4).map(|p| luma(p[0], p[1], p[2]))),
            Layout::Bgra8 => pixels.extend(row.chunks_exact(4).map(|p| luma(p[2], p[1], p[0]))),
            // U Y0 V Y1: the Y bytes are the odd ones.
            Layout::Uyvy => pixels.extend(row.chunks_exact(2).map(|p| p[1])),
            // Y0 U Y1 V: the Y bytes are the even ones.
            Layout::Yuyv => pixels.extend(row.chunks_exact(2).map(|p| p[0])),
        }
    }
    GrayImage::new(msg.width, msg.height, pixels).ok_or(ImageError::Empty { width: msg.width, height: msg.height })
}

/// Decodes a JPEG or PNG `CompressedImage` to grey.
pub fn decode_compressed(msg: &CompressedImage) -> Result<GrayImage, ImageError> {
    let fail = |reason: String| ImageError::Compressed { format: msg.format.clone(), reason };
    let mut reader = ::image::ImageReader::new(std::io::Cursor::new(&msg.data[..]))
        .with_guessed_format()
        .map_err(|e| fail(e.to_string()))?;
    let mut limits = ::image::Limits::default();
    limits.max_alloc = Some(MAX_PIXELS * 4);
    limits.max_image_width = Some(65_535);
    limits.max_image_height = Some(65_535);
    reader.limits(limits);
    if reader.format().is_none() {
        return Err(fail("not a JPEG or PNG stream".into()));
    }
    let decoded = reader.decode().map_err(|e| fail(e.to_string()))?.to_luma8();
    let (width, height) = decoded.dimensions();
    GrayImage::new(width, height, decoded.into_raw()).ok_or(ImageError::Empty { width, height })
}

/// Decodes a depth image: `16UC1`/`mono16` in millimetres or `32FC1` in metres. Zero, NaN,
/// infinite and negative depths become NaN (unknown).
pub fn decode_depth(msg: &Image) -> Result<DepthImage, ImageError> {
    let encoding = msg.encoding.to_ascii_lowercase();
    let big_endian = msg.is_bigendian != 0;
    let bytes_per_pixel = match encoding.as_str() {
        "16uc1" | "mono16" => 2,
        "32fc1" => 4,
        _ => return Err(ImageError::UnsupportedEncoding(msg.encoding.clone())),
    };
    // Sizes are checked against the data before anything is allocated from them.
    let rows = rows(msg, bytes_per_pixel)?;
    let mut metres = Vec::with_capacity(msg.width as usize * msg.height as usize);
    match bytes_per_pixel {
        2 => {
            for row in rows {
                metres.extend(row.chunks_exact(2).map(|p| {
                    let mm =
                        if big_endian { u16::from_be_bytes([p[0], p[1]]) } else { u16::from_le_bytes([p[0], p[1]]) };
                    DepthImage::metres_from_millimetres(mm)
                }));
            }
        }
        _ => {
            for row in rows {
                metres.extend(row.chunks_exact(4).map(|p| {
                    let b = [p[0], p[1], p[2], p[3]];
                    let d = if big_endian { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) };
                    if d.is_finite() && d > 0.0 {
                        d
                    } else {
                        f32::NAN
                    }
                }));
            }
        }
    }
    Ok(DepthImage { width: msg.width, height: msg.height, metres })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurd_claimed_sizes_are_refused_before_any_allocation() {
        // Found by the cdr_image fuzz target: the claimed size used to reserve memory first.
        for (w, h) in [(100_000, 100_000), (u32::MAX, u32::MAX), (4_000_000, 3)] {
            let msg = image("mono8", w, h, w, vec![0; 16]);
            assert!(decode_image(&msg).is_err());
            let msg = image("32FC1", w, h, w.saturating_mul(4), vec![0; 16]);
            assert!(decode_depth(&msg).is_err());
        }
    }

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image { encoding: encoding.into(), width, height, step, data, ..Default::default() }
    }

    #[test]
    fn rgb_and_bgr_give_the_same_grey() {
        // A red and a blue pixel.
        let rgb = image("rgb8", 2, 1, 6, vec![255, 0, 0, 0, 0, 255]);
        let bgr = image("bgr8", 2, 1, 6, vec![0, 0, 255, 255, 0, 0]);
        let g1 = decode_image(&rgb).unwrap();
        let g2 = decode_image(&bgr).unwrap();
        assert_eq!(g1, g2);
        assert_eq!(g1.pixels, vec![77, 29]);
        let rgba = image("rgba8", 2, 1, 8, vec![255, 0, 0, 9, 0, 0, 255, 9]);
        let bgra = image("bgra8", 2, 1, 8, vec![0, 0, 255, 9, 255, 0, 0, 9]);
        assert_eq!(decode_image(&rgba).unwrap(), g1);
        assert_eq!(decode_image(&bgra).unwrap(), g1);
    }

    #[test]
    fn step_padding_and_yuv_and_mono16() {
        let padded = image("mono8", 2, 2, 4, vec![1, 2, 99, 99, 3, 4, 99, 99]);
        assert_eq!(decode_image(&padded).unwrap().pixels, vec![1, 2, 3, 4]);
        let uyvy = image("yuv422", 2, 1, 4, vec![128, 10, 128, 20]);
        assert_eq!(decode_image(&uyvy).unwrap().pixels, vec![10, 20]);
        let yuyv = image("yuv422_yuy2", 2, 1, 4, vec![10, 128, 20, 128]);
        assert_eq!(decode_image(&yuyv).unwrap().pixels, vec![10, 20]);
        let mono16_le = image("mono16", 1, 1, 2, vec![0x34, 0x12]);
        assert_eq!(decode_image(&mono16_le).unwrap().pixels, vec![0x12]);
        let mut mono16_be = image("mono16", 1, 1, 2, vec![0x12, 0x34]);
        mono16_be.is_bigendian = 1;
        assert_eq!(decode_image(&mono16_be).unwrap().pixels, vec![0x12]);
    }

    #[test]
    fn malformed_images_are_refused() {
        assert!(matches!(decode_image(&image("mono8", 0, 5, 0, vec![])), Err(ImageError::Empty { .. })));
        assert!(matches!(
            decode_image(&image("mono8", 100_000, 100_000, 100_000, vec![0; 10])),
            Err(ImageError::TooLarge { .. })
        ));
        assert!(matches!(decode_image(&image("rgb8", 4, 1, 8, vec![0; 12])), Err(ImageError::StepTooSmall { .. })));
        assert!(matches!(decode_image(&image("mono8", 4, 4, 4, vec![0; 15])), Err(ImageError::DataTooShort { .. })));
        assert!(matches!(
            decode_image(&image("bayer_rggb8", 2, 2, 2, vec![0; 4])),
            Err(ImageError::UnsupportedEncoding(_))
        ));
        assert!(matches!(decode_image(&image("yuv422", 3, 1, 6, vec![0; 6])), Err(ImageError::OddYuvWidth(3))));
        let corrupt = CompressedImage {
            format: "jpeg".into(),
            data: vec![0xff, 0xd8, 0xff, 0x00, 1, 2, 3],
            ..Default::default()
        };
        assert!(matches!(decode_compressed(&corrupt), Err(ImageError::Compressed { .. })));
    }

    #[test]
    fn png_round_trip() {
        let mut png = Vec::new();
        let img = ::image::GrayImage::from_raw(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        img.write_to(&mut std::io::Cursor::new(&mut png), ::image::ImageFormat::Png).unwrap();
        let msg = CompressedImage { format: "png".into(), data: png, ..Default::default() };
        assert_eq!(decode_compressed(&msg).unwrap().pixels, vec![1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn depth_masks_invalid_values() {
        let mm = image("16UC1", 2, 1, 4, vec![0, 0, 0xe8, 0x03]);
        let d = decode_depth(&mm).unwrap();
        assert!(d.metres[0].is_nan());
        assert!((d.metres[1] - 1.0).abs() < 1e-6);
        let mut data = Vec::new();
        for v in [2.5f32, f32::NAN, f32::INFINITY, 0.0] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let m = decode_depth(&image("32FC1", 4, 1, 16, data)).unwrap();
        assert_eq!(m.metres[0], 2.5);
        assert!(m.metres[1..].iter().all(|v| v.is_nan()));
        assert!((m.valid_fraction() - 0.25).abs() < 1e-12);
    }
}
