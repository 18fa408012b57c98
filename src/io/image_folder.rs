//! A folder of images in KITTI layout: `image_0/` (or `image_2/`, or the folder itself) with
//! numbered PNG/JPEG files, and `times.txt` with one stamp in seconds per image; optionally
//! `depth/` with each image's metric depth (16-bit PNG, millimetres, 0 = no reading, the image's
//! name with `.png`).

use std::path::{Path, PathBuf};

use crate::core::frame::{DepthImage, GrayImage};

/// What is wrong with a folder or one of its images.
#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    /// The folder cannot be listed.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The folder or file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// No images found.
    #[error("no PNG or JPEG images in {0}")]
    NoImages(String),
    /// Stamps missing.
    #[error("{0}")]
    Times(String),
    /// One image does not decode.
    #[error("frame {index} ({path}): {why}")]
    Frame {
        /// Index in the sequence.
        index: usize,
        /// The file.
        path: String,
        /// What is wrong.
        why: String,
    },
}

/// An image sequence on disk.
#[derive(Debug, Clone)]
pub struct ImageFolder {
    /// Image files in order.
    pub files: Vec<PathBuf>,
    /// Stamp of each image, seconds.
    pub stamps: Vec<f64>,
    /// The folder's `depth/`, if it has one.
    pub depth_dir: Option<PathBuf>,
}

fn list_images(dir: &Path) -> Result<Vec<PathBuf>, FolderError> {
    let entries =
        std::fs::read_dir(dir).map_err(|source| FolderError::Io { path: dir.display().to_string(), source })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .map(|e| e.to_ascii_lowercase())
                .is_some_and(|e| e == "png" || e == "jpg" || e == "jpeg")
        })
        .collect();
    files.sort();
    Ok(files)
}

impl ImageFolder {
    /// Opens a folder. Stamps come from `times.txt` unless `fps` is given (or when the file is
    /// absent and `fps` is given).
    pub fn open(dir: &Path, fps: Option<f64>) -> Result<Self, FolderError> {
        let image_dir = ["image_0", "image_2"]
            .iter()
            .map(|d| dir.join(d))
            .find(|d| d.is_dir())
            .unwrap_or_else(|| dir.to_path_buf());
        let files = list_images(&image_dir)?;
        if files.is_empty() {
            return Err(FolderError::NoImages(image_dir.display().to_string()));
        }
        let stamps = match fps {
            Some(fps) if fps > 0.0 && fps.is_finite() => (0..files.len()).map(|i| i as f64 / fps).collect(),
            Some(fps) => return Err(FolderError::Times(format!("--fps {fps} must be positive"))),
            None => {
                let path = dir.join("times.txt");
                let text = std::fs::read_to_string(&path).map_err(|e| {
                    FolderError::Times(format!("{}: {e} (give --fps to use a fixed frame rate)", path.display()))
                })?;
                let stamps: Result<Vec<f64>, String> = text
                    .lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty())
                    .enumerate()
                    .map(|(i, l)| l.parse::<f64>().map_err(|e| format!("{}:{}: {e}", path.display(), i + 1)))
                    .collect();
                let stamps = stamps.map_err(FolderError::Times)?;
                if stamps.len() < files.len() {
                    return Err(FolderError::Times(format!(
                        "{} has {} stamps for {} images",
                        path.display(),
                        stamps.len(),
                        files.len()
                    )));
                }
                stamps[..files.len()].to_vec()
            }
        };
        let depth_dir = Some(dir.join("depth")).filter(|d| d.is_dir());
        Ok(ImageFolder { files, stamps, depth_dir })
    }

    /// Whether the folder has depth images.
    pub fn has_depth(&self) -> bool {
        self.depth_dir.is_some()
    }

    /// Decodes the depth image of image `index` (`depth/` + its name with `.png`): 16-bit
    /// millimetres, 0 no reading (NaN).
    pub fn load_depth(&self, index: usize) -> Result<DepthImage, FolderError> {
        let fail = |path: &Path, why: String| FolderError::Frame { index, path: path.display().to_string(), why };
        let (Some(dir), Some(image)) = (&self.depth_dir, self.files.get(index)) else {
            return Err(fail(Path::new("depth"), "no depth image".into()));
        };
        let mut name = image.file_stem().unwrap_or_default().to_os_string();
        name.push(".png");
        let path = dir.join(name);
        let decoded = image::open(&path).map_err(|e| fail(&path, e.to_string()))?;
        let image::DynamicImage::ImageLuma16(mm) = decoded else {
            return Err(fail(&path, "not a 16-bit grey PNG (millimetres)".into()));
        };
        let (width, height) = mm.dimensions();
        if width == 0 || height == 0 {
            return Err(fail(&path, "depth image has no pixels".into()));
        }
        let metres = mm.into_raw().into_iter().map(DepthImage::metres_from_millimetres).collect();
        Ok(DepthImage { width, height, metres })
    }

    /// Decodes image `index` to grey.
    pub fn load(&self, index: usize) -> Result<GrayImage, FolderError> {
        let path = self.files.get(index).ok_or_else(|| FolderError::Frame {
            index,
            path: String::new(),
            why: "no such frame".into(),
        })?;
        let fail = |why: String| FolderError::Frame { index, path: path.display().to_string(), why };
        let img = image::open(path).map_err(|e| fail(e.to_string()))?.to_luma8();
        let (w, h) = img.dimensions();
        GrayImage::new(w, h, img.into_raw()).ok_or_else(|| fail("image has no pixels".into()))
    }
}
