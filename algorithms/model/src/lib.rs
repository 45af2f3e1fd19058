//! Planar articulated models: a kinematic tree of revolute and prismatic
//! joints, read from TOML and validated, and the presets.
//!
//! One parameter per joint, in the order of the `[[joint]]` entries: an
//! angle in degrees for a revolute joint, a length in pixels for a
//! prismatic one. The frame of joint i is `parent · Motion_i(q_i) ·
//! Translate(link_i)`, with `Motion = R(θ)` (revolute) or a translation by
//! `q · axis` (prismatic). Image coordinates: x is the column, y the row.

pub mod kinematics;

use glam::DVec2;
use serde::Deserialize;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    #[error("model TOML: {0}")]
    Toml(String),
    #[error("model field {field}: {why}")]
    Field { field: String, why: String },
    #[error("unknown preset model `{0}` (expected arm2, arm3, arm6 or stick-figure)")]
    UnknownPreset(String),
    #[error("model `{0}`: no such file, and not a preset (arm2, arm3, arm6, stick-figure)")]
    NotFound(String),
    #[error("model {path}: {why}")]
    File { path: String, why: String },
}

fn field(field: impl Into<String>, why: impl Into<String>) -> ModelError {
    ModelError::Field {
        field: field.into(),
        why: why.into(),
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    Revolute,
    Prismatic,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBase {
    #[serde(default)]
    position: [f64; 2],
    #[serde(default)]
    angle: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    name: String,
    parent: Option<String>,
    kind: JointKind,
    axis: Option<[f64; 2]>,
    link: [f64; 2],
    limits: Option<[f64; 2]>,
    #[serde(default)]
    initial: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEffector {
    name: String,
    joint: String,
    #[serde(default)]
    offset: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawModel {
    name: String,
    base: Option<RawBase>,
    #[serde(rename = "joint", default)]
    joints: Vec<RawJoint>,
    #[serde(rename = "effector", default)]
    effectors: Vec<RawEffector>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    /// Index of the parent joint; `None` for a joint on the base.
    pub parent: Option<usize>,
    pub kind: JointKind,
    /// Prismatic: unit direction in the parent frame.
    pub axis: DVec2,
    pub link: DVec2,
    /// Inclusive; (-inf, inf) when absent.
    pub limits: (f64, f64),
    pub initial: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Effector {
    pub name: String,
    pub joint: usize,
    pub offset: DVec2,
}

/// A validated model. Joints come after their parents.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub name: String,
    pub base_position: DVec2,
    /// Radians.
    pub base_angle: f64,
    pub joints: Vec<Joint>,
    pub effectors: Vec<Effector>,
}

const PRESETS: [(&str, &str); 4] = [
    ("arm2", include_str!("../presets/arm2.toml")),
    ("arm3", include_str!("../presets/arm3.toml")),
    ("arm6", include_str!("../presets/arm6.toml")),
    ("stick-figure", include_str!("../presets/stick-figure.toml")),
];

impl Model {
    pub const PRESET_NAMES: [&'static str; 4] = ["arm2", "arm3", "arm6", "stick-figure"];

    pub fn preset(name: &str) -> Result<Model, ModelError> {
        let (_, text) = PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| ModelError::UnknownPreset(name.to_string()))?;
        Model::from_toml(text)
    }

    /// A model by name: a TOML file if `spec` is an existing path, else a
    /// preset; errors in a file are prefixed with its path.
    pub fn load(spec: &str) -> Result<Model, ModelError> {
        let path = std::path::Path::new(spec);
        if path.exists() {
            let file = |why: String| ModelError::File {
                path: spec.to_string(),
                why,
            };
            let text = std::fs::read_to_string(path).map_err(|e| file(e.to_string()))?;
            return Model::from_toml(&text).map_err(|e| file(e.to_string()));
        }
        if Model::PRESET_NAMES.contains(&spec) {
            return Model::preset(spec);
        }
        Err(ModelError::NotFound(spec.to_string()))
    }

    /// Parses and validates a model: unknown keys, missing fields, NaN or
    /// infinite numbers, duplicate names, dangling parents, a zero or
    /// non-finite prismatic axis, empty limits and initial values outside
    /// them are refused with the field named.
    pub fn from_toml(text: &str) -> Result<Model, ModelError> {
        let raw: RawModel = toml::from_str(text)
            .map_err(|e| ModelError::Toml(e.to_string().trim().replace('\n', " ")))?;
        let finite = |name: String, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(field(name, "must be finite"))
            }
        };
        let base = raw.base.unwrap_or(RawBase {
            position: [0.0, 0.0],
            angle: 0.0,
        });
        finite("base.position".into(), &base.position)?;
        finite("base.angle".into(), &[base.angle])?;
        if raw.joints.is_empty() {
            return Err(field("joint", "a model needs at least one [[joint]]"));
        }
        let mut joints: Vec<Joint> = Vec::with_capacity(raw.joints.len());
        for (i, j) in raw.joints.iter().enumerate() {
            let at = |f: &str| format!("joint[{i}] ({}).{f}", j.name);
            if j.name.is_empty() {
                return Err(field(format!("joint[{i}].name"), "must not be empty"));
            }
            if joints.iter().any(|k| k.name == j.name) {
                return Err(field(at("name"), "is used twice"));
            }
            let parent = match &j.parent {
                None => None,
                Some(p) => Some(joints.iter().position(|k| &k.name == p).ok_or_else(|| {
                    field(
                        at("parent"),
                        format!("`{p}` is not a joint listed before this one"),
                    )
                })?),
            };
            finite(at("link"), &j.link)?;
            finite(at("initial"), &[j.initial])?;
            let axis = match (j.kind, j.axis) {
                (JointKind::Revolute, Some(_)) => {
                    return Err(field(at("axis"), "only a prismatic joint has an axis"));
                }
                (JointKind::Revolute, None) => DVec2::X,
                (JointKind::Prismatic, a) => {
                    let a = DVec2::from(a.unwrap_or([1.0, 0.0]));
                    finite(at("axis"), &[a.x, a.y])?;
                    if a.length() < 1e-9 {
                        return Err(field(at("axis"), "must not be zero"));
                    }
                    a.normalize()
                }
            };
            let limits = match j.limits {
                None => (f64::NEG_INFINITY, f64::INFINITY),
                Some([lo, hi]) => {
                    finite(at("limits"), &[lo, hi])?;
                    if lo > hi {
                        return Err(field(at("limits"), format!("[{lo}, {hi}] is empty")));
                    }
                    (lo, hi)
                }
            };
            if j.initial < limits.0 || j.initial > limits.1 {
                return Err(field(
                    at("initial"),
                    format!(
                        "{} is outside the limits [{}, {}]",
                        j.initial, limits.0, limits.1
                    ),
                ));
            }
            joints.push(Joint {
                name: j.name.clone(),
                parent,
                kind: j.kind,
                axis,
                link: DVec2::from(j.link),
                limits,
                initial: j.initial,
            });
        }
        let mut effectors = Vec::with_capacity(raw.effectors.len());
        for (i, e) in raw.effectors.iter().enumerate() {
            let at = |f: &str| format!("effector[{i}] ({}).{f}", e.name);
            if raw.effectors[..i].iter().any(|o| o.name == e.name)
                || joints.iter().any(|j| j.name == e.name)
            {
                return Err(field(
                    at("name"),
                    "is already the name of a joint or effector",
                ));
            }
            let joint = joints
                .iter()
                .position(|j| j.name == e.joint)
                .ok_or_else(|| {
                    field(
                        at("joint"),
                        format!("`{}` is not a joint of the model", e.joint),
                    )
                })?;
            finite(at("offset"), &e.offset)?;
            effectors.push(Effector {
                name: e.name.clone(),
                joint,
                offset: DVec2::from(e.offset),
            });
        }
        Ok(Model {
            name: raw.name,
            base_position: DVec2::from(base.position),
            base_angle: base.angle.to_radians(),
            joints,
            effectors,
        })
    }

    /// Number of parameters (one per joint).
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    pub fn initial(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.initial).collect()
    }

    /// The model `s` times as large about its base: every link and
    /// effector offset scaled; joint limits and prismatic travel (pixels
    /// of the image, not of the body) unchanged.
    pub fn scaled(&self, s: f64) -> Model {
        let mut m = self.clone();
        m.scale_from(self, s);
        m
    }

    /// Makes this model (of `nominal`'s structure) `nominal` scaled by
    /// `s`, in place: nothing is allocated.
    pub fn scale_from(&mut self, nominal: &Model, s: f64) {
        for (j, n) in self.joints.iter_mut().zip(&nominal.joints) {
            j.link = n.link * s;
        }
        for (e, n) in self.effectors.iter_mut().zip(&nominal.effectors) {
            e.offset = n.offset * s;
        }
    }

    /// The length of the body: every link and effector offset, summed
    /// (what its skeleton's curves add up to, limbs apart).
    pub fn length(&self) -> f64 {
        self.joints.iter().map(|j| j.link.length()).sum::<f64>()
            + self
                .effectors
                .iter()
                .map(|e| e.offset.length())
                .sum::<f64>()
    }

    /// Clamps every parameter into its limits.
    pub fn clamp(&self, params: &mut [f64]) {
        for (p, j) in params.iter_mut().zip(&self.joints) {
            *p = p.clamp(j.limits.0, j.limits.1);
        }
    }

    /// Whether joint `i` moves the point attached to joint `j` (i is j or
    /// one of its ancestors).
    pub fn moves(&self, i: usize, j: usize) -> bool {
        let mut k = Some(j);
        while let Some(c) = k {
            if c == i {
                return true;
            }
            k = self.joints[c].parent;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_load() {
        for name in Model::PRESET_NAMES {
            let m = Model::preset(name).unwrap();
            assert_eq!(m.name, name);
        }
        assert_eq!(Model::preset("stick-figure").unwrap().effectors.len(), 5);
        assert!(matches!(
            Model::preset("arm9"),
            Err(ModelError::UnknownPreset(_))
        ));
    }

    #[test]
    fn bad_models_name_the_field() {
        let base =
            "name = \"m\"\n[[joint]]\nname = \"a\"\nkind = \"revolute\"\nlink = [10.0, 0.0]\n";
        let cases = [
            (format!("{base}initial = nan\n"), "joint[0] (a).initial"),
            (format!("{base}limits = [10.0, -10.0]\n"), "joint[0] (a).limits"),
            (format!("{base}limits = [10.0, 20.0]\n"), "joint[0] (a).initial"),
            (format!("{base}colour = 1\n"), "unknown field `colour`"),
            (format!("{base}[[effector]]\nname = \"e\"\njoint = \"b\"\n"), "effector[0] (e).joint"),
            (format!("{base}[[joint]]\nname = \"b\"\nparent = \"z\"\nkind = \"revolute\"\nlink = [1.0, 0.0]\n"), "joint[1] (b).parent"),
            (format!("{base}[[joint]]\nname = \"a\"\nkind = \"revolute\"\nlink = [1.0, 0.0]\n"), "joint[1] (a).name"),
            (format!("{base}[[joint]]\nname = \"p\"\nkind = \"prismatic\"\naxis = [0.0, 0.0]\nlink = [1.0, 0.0]\n"), "joint[1] (p).axis"),
            ("name = \"m\"\n[base]\nposition = [inf, 0.0]\n[[joint]]\nname = \"a\"\nkind = \"revolute\"\nlink = [1.0, 0.0]\n".to_string(), "base.position"),
            ("name = \"m\"\n".to_string(), "at least one"),
            (format!("{base}kind2 = 3\n").replace("kind = \"revolute\"", "kind = \"hinge\""), "hinge"),
        ];
        for (text, needle) in cases {
            let err = Model::from_toml(&text).unwrap_err().to_string();
            assert!(
                err.contains(needle),
                "{text}\n-> {err}\n(expected `{needle}`)"
            );
            assert!(!err.contains('\n'), "one line: {err}");
        }
    }
}
