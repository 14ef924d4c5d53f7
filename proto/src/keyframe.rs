//! RGB-D keyframes on the wire: depth as a 16-bit greyscale PNG (lossless), colour as JPEG, with
//! the camera's intrinsics and its pose in the map frame. The station de-projects.

use crate::geometry::Pose3;
use image::{ExtendedColorType, ImageEncoder, ImageFormat, ImageReader, Limits};
use serde::{Deserialize, Serialize};
use std::io::Cursor;

/// Pinhole intrinsics of the camera that took a frame (pixels).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
}

/// Everything about a keyframe but its pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyframeHeader {
    /// Unique id, given by the agent.
    pub id: u64,
    /// When it was taken (s, robot clock).
    pub stamp: f64,
    /// The camera's pose in the map frame (optical frame: z forward, x right, y down).
    pub camera_pose: Pose3,
    /// The camera.
    pub intrinsics: Intrinsics,
    /// Metres per depth unit (0.001 for millimetres).
    pub depth_scale: f64,
}

/// One RGB-D keyframe as sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// Id, time, pose and camera.
    pub header: KeyframeHeader,
    /// Depth, one `u16` per pixel (0 = no return), as a 16-bit greyscale PNG.
    pub depth_png: Vec<u8>,
    /// Colour, RGB, as a JPEG.
    pub colour_jpeg: Vec<u8>,
}

/// What is wrong with a keyframe.
#[derive(Debug, thiserror::Error)]
pub enum KeyframeError {
    /// Pixels given do not match the intrinsics' size.
    #[error("keyframe {id}: {what} has {found} values, the {width}×{height} image needs {need}")]
    WrongSize {
        /// The keyframe.
        id: u64,
        /// Depth or colour.
        what: &'static str,
        /// Values given.
        found: usize,
        /// Values needed.
        need: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// An image does not encode or decode.
    #[error("keyframe {id}: {what} image: {source}")]
    Image {
        /// The keyframe.
        id: u64,
        /// Depth or colour.
        what: &'static str,
        /// What the codec said.
        source: image::ImageError,
    },
    /// The decoded image is not the size the intrinsics say.
    #[error("keyframe {id}: {what} image is {found:?}, the intrinsics say {need:?}")]
    WrongDimensions {
        /// The keyframe.
        id: u64,
        /// Depth or colour.
        what: &'static str,
        /// Size found.
        found: (u32, u32),
        /// Size expected.
        need: (u32, u32),
    },
}

/// Largest image side accepted (pixels): beyond any RGB-D camera, and a bound on what a hostile
/// header can make the decoder allocate.
pub const MAX_SIDE: u32 = 4096;

impl Keyframe {
    /// Packs a frame. `depth` has one value per pixel, `rgb` three bytes per pixel, row-major.
    pub fn pack(
        header: KeyframeHeader,
        depth: &[u16],
        rgb: &[u8],
        jpeg_quality: u8,
    ) -> Result<Self, KeyframeError> {
        let id = header.id;
        let (w, h) = (header.intrinsics.width, header.intrinsics.height);
        let pixels = w as usize * h as usize;
        let size_error = |what, found, need| KeyframeError::WrongSize {
            id,
            what,
            found,
            need,
            width: w,
            height: h,
        };
        if depth.len() != pixels {
            return Err(size_error("depth", depth.len(), pixels));
        }
        if rgb.len() != 3 * pixels {
            return Err(size_error("colour", rgb.len(), 3 * pixels));
        }
        let mut depth_png = Vec::new();
        // PNG wants 16-bit samples big-endian; the encoder takes them in native order.
        let depth_bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_ne_bytes()).collect();
        image::codecs::png::PngEncoder::new_with_quality(
            &mut depth_png,
            image::codecs::png::CompressionType::Best,
            image::codecs::png::FilterType::Adaptive,
        )
        .write_image(&depth_bytes, w, h, ExtendedColorType::L16)
        .map_err(|source| KeyframeError::Image {
            id,
            what: "depth",
            source,
        })?;
        let mut colour_jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut colour_jpeg, jpeg_quality)
            .write_image(rgb, w, h, ExtendedColorType::Rgb8)
            .map_err(|source| KeyframeError::Image {
                id,
                what: "colour",
                source,
            })?;
        Ok(Self {
            header,
            depth_png,
            colour_jpeg,
        })
    }

    fn decode(
        &self,
        what: &'static str,
        bytes: &[u8],
        format: ImageFormat,
    ) -> Result<image::DynamicImage, KeyframeError> {
        let mut reader = ImageReader::with_format(Cursor::new(bytes), format);
        let mut limits = Limits::default();
        limits.max_image_width = Some(MAX_SIDE);
        limits.max_image_height = Some(MAX_SIDE);
        limits.max_alloc = Some(u64::from(MAX_SIDE) * u64::from(MAX_SIDE) * 8);
        reader.limits(limits);
        let image = reader.decode().map_err(|source| KeyframeError::Image {
            id: self.header.id,
            what,
            source,
        })?;
        let need = (self.header.intrinsics.width, self.header.intrinsics.height);
        let found = (image.width(), image.height());
        if found != need {
            return Err(KeyframeError::WrongDimensions {
                id: self.header.id,
                what,
                found,
                need,
            });
        }
        Ok(image)
    }

    /// The depth image, one value per pixel, row-major, exactly as packed.
    pub fn depth(&self) -> Result<Vec<u16>, KeyframeError> {
        Ok(self
            .decode("depth", &self.depth_png, ImageFormat::Png)?
            .into_luma16()
            .into_raw())
    }

    /// The colour image, RGB, row-major (JPEG: close to what was packed, not equal).
    pub fn colour(&self) -> Result<Vec<u8>, KeyframeError> {
        Ok(self
            .decode("colour", &self.colour_jpeg, ImageFormat::Jpeg)?
            .into_rgb8()
            .into_raw())
    }
}
