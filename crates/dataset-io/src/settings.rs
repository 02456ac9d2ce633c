//! ORB-SLAM2 settings files (OpenCV YAML: `Camera.fx`, `ORBextractor.nFeatures`, `LEFT.K`, ...).

use std::path::Path;

use crate::yaml::YamlFile;
use crate::{Error, Result};

/// Parameters of the ORB extractor (`ORBextractor.*`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbSettings {
    /// Features per image over all pyramid levels (`nFeatures`).
    pub n_features: usize,
    /// Scale between consecutive pyramid levels (`scaleFactor`), > 1.
    pub scale_factor: f64,
    /// Number of pyramid levels (`nLevels`).
    pub n_levels: usize,
    /// FAST threshold tried first in every cell (`iniThFAST`).
    pub ini_th_fast: u8,
    /// FAST threshold used where the first finds nothing (`minThFAST`).
    pub min_th_fast: u8,
}

impl Default for OrbSettings {
    /// ORB-SLAM2's KITTI stereo values: 2000 features, scale 1.2, 8 levels, FAST 20/7.
    fn default() -> Self {
        Self { n_features: 2000, scale_factor: 1.2, n_levels: 8, ini_th_fast: 20, min_th_fast: 7 }
    }
}

/// Pinhole intrinsics and radial-tangential distortion (`Camera.*`), pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraSettings {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// OpenCV distortion `k1 k2 p1 p2 k3` (all zero for rectified images).
    pub distortion: [f64; 5],
    /// Image width and height in pixels, when the file gives them (`Camera.width`, `Camera.height`).
    pub size: Option<(u32, u32)>,
    /// Frame rate, frames per second (`Camera.fps`; ORB-SLAM2 takes 30 when absent or zero).
    pub fps: f64,
    /// Colour order of colour images: `true` for RGB, `false` for BGR (`Camera.RGB`).
    pub rgb: bool,
}

/// One camera's rectification, as ORB-SLAM2's `LEFT.*` / `RIGHT.*` entries (all matrices row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct RectificationSide {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Distortion coefficients of the raw camera (`D`, OpenCV order).
    pub distortion: Vec<f64>,
    /// Raw camera matrix (`K`).
    pub k: [f64; 9],
    /// Rectifying rotation (`R`).
    pub r: [f64; 9],
    /// Projection of the rectified camera (`P`).
    pub p: [f64; 12],
}

/// Everything an ORB-SLAM2 settings file says.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// The (left) camera.
    pub camera: CameraSettings,
    /// Stereo baseline times fx (`Camera.bf`), pixel·metres; stereo and RGB-D only.
    pub bf: Option<f64>,
    /// Close/far threshold in baselines (`ThDepth`); stereo and RGB-D only.
    pub th_depth: Option<f64>,
    /// Depth image value per metre (`DepthMapFactor`); RGB-D only (TUM: 5000).
    pub depth_map_factor: Option<f64>,
    /// The ORB extractor.
    pub orb: OrbSettings,
    /// Rectification of an unrectified stereo pair (`LEFT.*` and `RIGHT.*`), when present.
    pub rectification: Option<[RectificationSide; 2]>,
}

impl Settings {
    /// Reads an ORB-SLAM2 settings file. `Camera.fx/fy/cx/cy` are required; `ORBextractor.*`
    /// default to [`OrbSettings::default`] when absent.
    pub fn read(path: &Path) -> Result<Self> {
        Self::from_yaml(&YamlFile::read(path)?)
    }

    /// Interprets an already parsed file.
    pub fn from_yaml(file: &YamlFile) -> Result<Self> {
        let path = file.path();
        let num =
            |key: &str, default: f64| -> Result<f64> { Ok(file.optional_number(key)?.unwrap_or(default)) };
        let size = match (file.optional_number("Camera.width")?, file.optional_number("Camera.height")?) {
            (Some(w), Some(h)) => Some((to_u32(path, "Camera.width", w)?, to_u32(path, "Camera.height", h)?)),
            _ => None,
        };
        let fps = num("Camera.fps", 30.0)?;
        let camera = CameraSettings {
            fx: file.number("Camera.fx")?,
            fy: file.number("Camera.fy")?,
            cx: file.number("Camera.cx")?,
            cy: file.number("Camera.cy")?,
            distortion: [
                num("Camera.k1", 0.0)?,
                num("Camera.k2", 0.0)?,
                num("Camera.p1", 0.0)?,
                num("Camera.p2", 0.0)?,
                num("Camera.k3", 0.0)?,
            ],
            size,
            fps: if fps > 0.0 { fps } else { 30.0 },
            rgb: num("Camera.RGB", 1.0)? != 0.0,
        };
        if camera.fx <= 0.0 || camera.fy <= 0.0 {
            return Err(Error::invalid(path, "Camera.fx and Camera.fy must be positive"));
        }
        let defaults = OrbSettings::default();
        let orb = OrbSettings {
            n_features: to_u32(
                path,
                "ORBextractor.nFeatures",
                num("ORBextractor.nFeatures", defaults.n_features as f64)?,
            )? as usize,
            scale_factor: num("ORBextractor.scaleFactor", defaults.scale_factor)?,
            n_levels: to_u32(
                path,
                "ORBextractor.nLevels",
                num("ORBextractor.nLevels", defaults.n_levels as f64)?,
            )? as usize,
            ini_th_fast: to_u8(
                path,
                "ORBextractor.iniThFAST",
                num("ORBextractor.iniThFAST", defaults.ini_th_fast.into())?,
            )?,
            min_th_fast: to_u8(
                path,
                "ORBextractor.minThFAST",
                num("ORBextractor.minThFAST", defaults.min_th_fast.into())?,
            )?,
        };
        validate_orb(path, &orb)?;
        let rectification = match (file.get("LEFT.K"), file.get("RIGHT.K")) {
            (Some(_), Some(_)) => Some([side(file, "LEFT")?, side(file, "RIGHT")?]),
            (None, None) => None,
            _ => return Err(Error::invalid(path, "LEFT.* and RIGHT.* rectification must come together")),
        };
        Ok(Self {
            camera,
            bf: file.optional_number("Camera.bf")?,
            th_depth: file.optional_number("ThDepth")?,
            depth_map_factor: file.optional_number("DepthMapFactor")?,
            orb,
            rectification,
        })
    }

    /// The stereo baseline in metres (`bf / fx`), when the file gives `Camera.bf`.
    pub fn baseline_m(&self) -> Option<f64> {
        self.bf.map(|bf| bf / self.camera.fx)
    }
}

fn validate_orb(path: &Path, orb: &OrbSettings) -> Result<()> {
    let problem = if orb.n_features == 0 {
        Some("ORBextractor.nFeatures must be positive")
    } else if !(orb.scale_factor > 1.0 && orb.scale_factor < 4.0) {
        Some("ORBextractor.scaleFactor must be in (1, 4)")
    } else if !(1..=32).contains(&orb.n_levels) {
        Some("ORBextractor.nLevels must be in 1..=32")
    } else if orb.min_th_fast == 0 || orb.min_th_fast > orb.ini_th_fast {
        Some("ORBextractor.minThFAST must be positive and at most iniThFAST")
    } else {
        None
    };
    problem.map_or(Ok(()), |p| Err(Error::invalid(path, p)))
}

fn to_u32(path: &Path, key: &str, v: f64) -> Result<u32> {
    if v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
        Ok(v as u32)
    } else {
        Err(Error::invalid(path, format!("`{key}` must be a non-negative integer, got {v}")))
    }
}

fn to_u8(path: &Path, key: &str, v: f64) -> Result<u8> {
    let n = to_u32(path, key, v)?;
    u8::try_from(n).map_err(|_| Error::invalid(path, format!("`{key}` must be at most 255, got {n}")))
}

fn fixed<const N: usize>(v: Vec<f64>) -> [f64; N] {
    v.try_into().unwrap_or_else(|_| unreachable!("shape checked by the caller"))
}

fn side(file: &YamlFile, prefix: &str) -> Result<RectificationSide> {
    let path = file.path();
    let matrix = |name: &str, rows: usize, cols: usize| -> Result<Vec<f64>> {
        let key = format!("{prefix}.{name}");
        let node =
            file.get(&key).ok_or_else(|| Error::invalid(path, format!("missing required key `{key}`")))?;
        let (r, c, data) = file.matrix(node, &key)?;
        if rows > 0 && (r, c) != (rows, cols) {
            return Err(Error::parse(path, node.line, format!("`{key}` must be {rows}×{cols}, is {r}×{c}")));
        }
        Ok(data)
    };
    Ok(RectificationSide {
        width: to_u32(path, &format!("{prefix}.width"), file.number(&format!("{prefix}.width"))?)?,
        height: to_u32(path, &format!("{prefix}.height"), file.number(&format!("{prefix}.height"))?)?,
        distortion: matrix("D", 0, 0)?,
        k: fixed(matrix("K", 3, 3)?),
        r: fixed(matrix("R", 3, 3)?),
        p: fixed(matrix("P", 3, 4)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const KITTI: &str = "%YAML:1.0\nCamera.fx: 718.856\nCamera.fy: 718.856\nCamera.cx: 607.1928\n\
Camera.cy: 185.2157\nCamera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\nCamera.width: 1241\n\
Camera.height: 376\nCamera.fps: 10.0\nCamera.bf: 386.1448\nCamera.RGB: 1\nThDepth: 35\n\
ORBextractor.nFeatures: 2000\nORBextractor.scaleFactor: 1.2\nORBextractor.nLevels: 8\n\
ORBextractor.iniThFAST: 20\nORBextractor.minThFAST: 7\n";

    fn parse(text: &str) -> Result<Settings> {
        Settings::from_yaml(&YamlFile::parse(Path::new("set.yaml"), text)?)
    }

    #[test]
    fn reads_orbslam2_kitti_settings() {
        let s = parse(KITTI).unwrap();
        assert_eq!(s.camera.fx, 718.856);
        assert_eq!(s.camera.size, Some((1241, 376)));
        assert!((s.baseline_m().unwrap() - 0.5371657).abs() < 1e-6);
        assert_eq!(s.th_depth, Some(35.0));
        assert_eq!(s.orb, OrbSettings::default());
        assert!(s.rectification.is_none());
    }

    #[test]
    fn reads_stereo_rectification() {
        let mut text = KITTI.to_string();
        for side in ["LEFT", "RIGHT"] {
            text.push_str(&format!(
                "{side}.height: 480\n{side}.width: 752\n{side}.D: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   \
data:[-0.28, 0.07, 0.0002, 1.7e-05, 0.0]\n{side}.K: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   \
data: [458.654, 0.0, 367.215, 0.0, 457.296, 248.375, 0.0, 0.0, 1.0]\n{side}.R:  !!opencv-matrix\n   rows: 3\n   \
cols: 3\n   dt: d\n   data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n{side}.P:  !!opencv-matrix\n   rows: 3\n   cols: 4\n   \
dt: d\n   data: [435.2, 0, 367.4, 0,  0, 435.2, 252.2, 0,  0, 0, 1, 0]\n"
            ));
        }
        let s = parse(&text).unwrap();
        let [left, right] = s.rectification.unwrap();
        assert_eq!((left.width, left.height), (752, 480));
        assert_eq!(left.distortion.len(), 5);
        assert_eq!(right.k[2], 367.215);
        assert_eq!(left.p[2], 367.4);
    }

    #[test]
    fn bad_values_are_errors() {
        let cases = [
            (KITTI.replace("Camera.fx: 718.856\n", ""), "missing required key `Camera.fx`"),
            (KITTI.replace("nLevels: 8", "nLevels: 0"), "nLevels must be in 1..=32"),
            (KITTI.replace("iniThFAST: 20", "iniThFAST: 300"), "at most 255"),
            (KITTI.replace("minThFAST: 7", "minThFAST: 25"), "at most iniThFAST"),
            (KITTI.replace("scaleFactor: 1.2", "scaleFactor: 1.0"), "scaleFactor"),
            (KITTI.replace("nFeatures: 2000", "nFeatures: 12.5"), "non-negative integer"),
            (KITTI.replace("Camera.bf: 386.1448", "Camera.bf: .nan"), "not a finite number"),
            (format!("{KITTI}LEFT.K: [1]\n"), "must come together"),
        ];
        for (text, needle) in cases {
            let message = parse(&text).unwrap_err().to_string();
            assert!(message.starts_with("set.yaml") && message.contains(needle), "{message} / {needle}");
        }
    }
}
