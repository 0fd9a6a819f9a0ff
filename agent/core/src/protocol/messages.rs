//! The messages exchanged by the agent and the arm controller.
//!
//! Every message is one variant of [`Message`], encoded with postcard (see
//! `docs/protocol.md` for the byte-level rules). The wire tags are those of
//! the private `protocol::wire` module: one per variant in declaration order, plus tag 7 for a
//! [`Classify`] that names its target (protocol revision 2). Tags never
//! change; new messages are appended at the end.
//!
//! Three families:
//! * **requests** carry the sender's own sequence number (`seq`) and are
//!   acknowledged with [`Ack`]: [`Classify`] (controller to agent) and
//!   [`MoveTo`] (agent to controller);
//! * **replies** carry the sequence number of the request they answer:
//!   [`Arrived`] answers a move, [`Verdict`] answers a classify request, and an
//!   [`ErrorReport`] with `seq: Some(..)` refuses either;
//! * **control**: [`Ack`], [`Heartbeat`] and an [`ErrorReport`] with `seq: None`.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::wire::Tagged;

/// Capacity of [`Verdict::viewpoints`]: all six viewpoints of the paper.
pub const MAX_VIEWPOINTS: usize = 6;
/// Capacity, in UTF-8 bytes, of [`ErrorReport::text`].
pub const MAX_ERROR_TEXT: usize = 32;

/// The viewpoint ids (0..=5, paper Figure 4) used for a verdict, in the order
/// they were taken.
pub type Viewpoints = heapless::Vec<u8, MAX_VIEWPOINTS>;
/// The short human-readable text of an [`ErrorReport`].
pub type ErrorText = heapless::String<MAX_ERROR_TEXT>;

/// A rigid pose on the wire: the camera (or tool) frame expressed in the robot
/// base frame, as the transform camera-to-base.
///
/// 28 bytes: seven little-endian IEEE-754 `f32`, no length prefix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Translation `[x, y, z]` in metres, robot base frame.
    pub xyz: [f32; 3],
    /// Rotation as a unit quaternion in the order `[x, y, z, w]` (vector part
    /// first, scalar part last; nalgebra's storage order, as ROS).
    pub xyzw: [f32; 4],
}

/// Why a wire [`Pose`] is not a usable rigid transform.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// A component is NaN or infinite.
    #[error("pose field {field} is not finite")]
    NotFinite {
        /// `"xyz"` or `"xyzw"`.
        field: &'static str,
    },
    /// The quaternion's norm is farther than [`Pose::UNIT_TOLERANCE`] from 1.
    #[error("pose quaternion has norm {norm}, expected 1 within 1e-3")]
    NotUnit {
        /// The norm that was found.
        norm: f32,
    },
}

impl Pose {
    /// How far from 1 the quaternion norm may be (f32 rounding of a unit
    /// quaternion written by another program stays far below this).
    pub const UNIT_TOLERANCE: f32 = 1e-3;

    /// The identity pose (origin, no rotation).
    pub const IDENTITY: Pose = Pose {
        xyz: [0.0; 3],
        xyzw: [0.0, 0.0, 0.0, 1.0],
    };

    /// The rigid transform, after checking that every component is finite and
    /// the quaternion is a unit quaternion (it is renormalised exactly).
    pub fn to_isometry(&self) -> Result<Isometry3<f32>, PoseError> {
        if !self.xyz.iter().all(|v| v.is_finite()) {
            return Err(PoseError::NotFinite { field: "xyz" });
        }
        if !self.xyzw.iter().all(|v| v.is_finite()) {
            return Err(PoseError::NotFinite { field: "xyzw" });
        }
        let [x, y, z, w] = self.xyzw;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if libm::fabsf(norm - 1.0) > Self::UNIT_TOLERANCE {
            return Err(PoseError::NotUnit { norm });
        }
        Ok(Isometry3::from_parts(
            Translation3::new(self.xyz[0], self.xyz[1], self.xyz[2]),
            UnitQuaternion::new_normalize(q),
        ))
    }
}

impl From<&Isometry3<f32>> for Pose {
    fn from(iso: &Isometry3<f32>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Pose {
            xyz: [t.x, t.y, t.z],
            xyzw: [q.i, q.j, q.k, q.w],
        }
    }
}

impl From<Isometry3<f32>> for Pose {
    fn from(iso: Isometry3<f32>) -> Self {
        Pose::from(&iso)
    }
}

impl TryFrom<Pose> for Isometry3<f32> {
    type Error = PoseError;
    fn try_from(p: Pose) -> Result<Self, PoseError> {
        p.to_isometry()
    }
}

/// Controller to agent, request: the camera is at the pepper's initial
/// viewpoint (viewpoint 0); classify the pepper. Answered by a [`Verdict`].
///
/// Without a target it goes on the wire as tag 0 (`seq`, `pepper_id`,
/// `camera`), byte for byte as in revision 1 of the protocol; with one as
/// tag 7, `ClassifyTarget` (the same fields, then `target`), which a
/// revision-1 agent does not decode (`docs/protocol.md` section 4.1).
#[derive(Clone, Debug, PartialEq)]
pub struct Classify {
    /// The controller's sequence number for this request (varint `u32`).
    pub seq: u32,
    /// The controller's id of the pepper (varint `u32`), echoed in the verdict.
    pub pepper_id: u32,
    /// Where the camera is now, camera-to-base.
    pub camera: Pose,
    /// The pepper the controller means: its estimate of the pepper's centre
    /// `[x, y, z]` in metres, robot base frame (three `f32`), e.g. from its
    /// own detector, a few centimetres off. `None`: the pepper nearest the
    /// optical axis at the working distance.
    pub target: Option<[f32; 3]>,
}

/// Why the target of a [`Classify`] is refused (`ErrorCode 2`, bad request).
/// The messages fit an [`ErrorReport`] text (at most 32 bytes).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// A coordinate is NaN or infinite.
    #[error("target not finite")]
    NotFinite,
    /// The target is not in front of the camera at viewpoint 0: at most
    /// [`Classify::MIN_TARGET_DEPTH_M`] along the optical axis (behind the
    /// camera, or in the lens). Usually a point given in the camera frame
    /// instead of the base frame.
    #[error("target not in front (z {depth_m:.2} m)")]
    NotInFront {
        /// Its depth along the optical axis, m.
        depth_m: f32,
    },
    /// The target is farther than [`Classify::MAX_TARGET_DEPTH_M`] along
    /// the optical axis: not a pepper the camera at viewpoint 0 is looking at.
    #[error("target beyond 2 m (z {depth_m:.2} m)")]
    TooFar {
        /// Its depth along the optical axis, m.
        depth_m: f32,
    },
}

impl Classify {
    /// Nearest accepted target depth along the optical axis, m.
    pub const MIN_TARGET_DEPTH_M: f32 = 0.01;
    /// Farthest accepted target depth along the optical axis, m (the lab's
    /// working distance is 0.25 m, a greenhouse's 0.4-0.6 m).
    pub const MAX_TARGET_DEPTH_M: f32 = 2.0;

    /// The target in the frame of the camera at `camera` (its pose,
    /// camera-to-base, as [`Pose::to_isometry`] gives it), after checking it:
    /// finite, and in front of the camera within
    /// [`MIN_TARGET_DEPTH_M`](Self::MIN_TARGET_DEPTH_M)..=[`MAX_TARGET_DEPTH_M`](Self::MAX_TARGET_DEPTH_M)
    /// along its optical axis. `Ok(None)` without a target.
    pub fn target_in_camera(
        &self,
        camera: &Isometry3<f32>,
    ) -> Result<Option<Vector3<f32>>, TargetError> {
        let Some([x, y, z]) = self.target else {
            return Ok(None);
        };
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            return Err(TargetError::NotFinite);
        }
        let local = camera.inverse_transform_point(&Point3::new(x, y, z)).coords;
        let depth_m = local.z;
        if depth_m.is_nan() || depth_m < Self::MIN_TARGET_DEPTH_M {
            return Err(TargetError::NotInFront { depth_m });
        }
        if depth_m > Self::MAX_TARGET_DEPTH_M {
            return Err(TargetError::TooFar { depth_m });
        }
        Ok(Some(local))
    }
}

/// Agent to controller, request: move the camera to a viewpoint. Answered by
/// [`Arrived`] (or an [`ErrorReport`] if the arm cannot go there).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MoveTo {
    /// The agent's sequence number for this request (varint `u32`).
    pub seq: u32,
    /// The paper's viewpoint id, 0..=5 (one raw byte).
    pub viewpoint: u8,
    /// The camera pose to reach, camera-to-base.
    pub target: Pose,
}

/// Either direction: the request with this sequence number was received
/// (duplicates are acknowledged again, but executed once).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ack {
    /// The sequence number of the acknowledged request (varint `u32`).
    pub seq: u32,
}

/// Controller to agent, reply to [`MoveTo`]: the arm stopped at `reached`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Arrived {
    /// The sequence number of the [`MoveTo`] request (varint `u32`).
    pub seq: u32,
    /// The camera pose actually reached (forward kinematics), camera-to-base.
    pub reached: Pose,
}

/// Agent to controller, reply to [`Classify`]: the maturity decision.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// The sequence number of the [`Classify`] request (varint `u32`).
    pub seq: u32,
    /// The pepper id of that request (varint `u32`).
    pub pepper_id: u32,
    /// `true` for mature, `false` for immature (one byte, 0 or 1).
    pub mature: bool,
    /// The classification certainty `p_class` in 0..=1 (`f32`).
    pub certainty: f32,
    /// The viewpoints whose images the verdict uses, in order (length varint,
    /// then one byte per id); `[0]` or `[0, j]` with the paper's method.
    pub viewpoints: Viewpoints,
    /// The expected gain of the extra-viewpoint decision, `(p_adv - p_class) *
    /// c_pepper`, in EUR (`f32`).
    pub expected_gain_eur: f32,
    /// The cost of the extra viewpoint `t_av * c_robot` in EUR (`f32`).
    pub cost_eur: f32,
    /// `true` when a requested move did not complete (refused, timed out, or
    /// the link failed), so the verdict rests on fewer views than decided.
    pub degraded: bool,
}

/// A numeric error code (varint `u16`). Codes below 256 are defined here; the
/// rest are free for the two programs' private use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ErrorCode(pub u16);

impl ErrorCode {
    /// The arm cannot reach the requested pose (reply to [`MoveTo`]).
    pub const UNREACHABLE: ErrorCode = ErrorCode(1);
    /// The request is malformed (a non-finite or non-unit pose, an unknown
    /// viewpoint id).
    pub const BAD_REQUEST: ErrorCode = ErrorCode(2);
    /// The receiver is busy with another request of the same kind.
    pub const BUSY: ErrorCode = ErrorCode(3);
    /// The agent's camera failed (no frame, no depth).
    pub const CAMERA: ErrorCode = ErrorCode(4);
    /// The agent found no pepper in the image.
    pub const NO_PEPPER: ErrorCode = ErrorCode(5);
    /// Any other internal failure.
    pub const INTERNAL: ErrorCode = ErrorCode(6);
    /// Record mode (`pepper-agent record`): the pepper's views were saved to
    /// the dataset; no verdict is given. Not a failure.
    pub const RECORDED: ErrorCode = ErrorCode(7);
    /// The agent dropped the `Classify` after a link reset
    /// (`docs/protocol.md` section 3.1): present the pepper again under a new
    /// number.
    pub const ABANDONED: ErrorCode = ErrorCode(8);
}

/// Either direction: an error. With `seq: Some(s)` it is the (final) reply to
/// request `s`; with `None` it is a notice not tied to a request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorReport {
    /// The request this refuses (option tag byte 0 or 1, then varint `u32`).
    pub seq: Option<u32>,
    /// What went wrong.
    pub code: ErrorCode,
    /// A short description (length varint, then at most 32 UTF-8 bytes).
    pub text: ErrorText,
}

impl ErrorReport {
    /// An error report whose text is `text`, cut at a character boundary to
    /// fit [`MAX_ERROR_TEXT`] bytes.
    pub fn new(seq: Option<u32>, code: ErrorCode, text: &str) -> Self {
        let mut out = ErrorText::new();
        for c in text.chars() {
            if out.push(c).is_err() {
                break;
            }
        }
        ErrorReport {
            seq,
            code,
            text: out,
        }
    }
}

/// Either direction, periodically: the sender is alive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Heartbeat {
    /// A random non-zero number drawn at the sender's boot (fixed 8 bytes,
    /// little-endian, not a varint): a new value means the sender restarted.
    #[serde(with = "postcard::fixint::le")]
    pub nonce: u64,
    /// The last nonce the sender heard from the receiver, 0 if none yet (fixed
    /// 8 bytes, little-endian). A node executes requests only after the peer
    /// has echoed its current nonce, so a request sent to an earlier boot of
    /// the node is never executed by this one.
    #[serde(with = "postcard::fixint::le")]
    pub peer_nonce: u64,
    /// Heartbeats sent since boot (varint `u32`, wrapping).
    pub count: u32,
}

/// One message on the link. The first byte on the wire is the tag shown in
/// each variant's doc: its declaration order, except that a [`Classify`]
/// naming a target goes as tag 7 (the private `protocol::wire` module holds
/// the tag table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(into = "Tagged", from = "Tagged")]
pub enum Message {
    /// Tag 0: [`Classify`] without a target; tag 7 (`ClassifyTarget`) with one.
    Classify(Classify),
    /// Tag 1: [`MoveTo`].
    MoveTo(MoveTo),
    /// Tag 2: [`Ack`].
    Ack(Ack),
    /// Tag 3: [`Arrived`].
    Arrived(Arrived),
    /// Tag 4: [`Verdict`].
    Verdict(Verdict),
    /// Tag 5: [`ErrorReport`].
    Error(ErrorReport),
    /// Tag 6: [`Heartbeat`].
    Heartbeat(Heartbeat),
}

impl Message {
    /// The message's name, for logs and error messages.
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Classify(_) => "classify",
            Message::MoveTo(_) => "move",
            Message::Ack(_) => "ack",
            Message::Arrived(_) => "arrived",
            Message::Verdict(_) => "verdict",
            Message::Error(_) => "error",
            Message::Heartbeat(_) => "heartbeat",
        }
    }

    /// The sender's own sequence number if this is a request (classify, move).
    pub fn request_seq(&self) -> Option<u32> {
        match self {
            Message::Classify(m) => Some(m.seq),
            Message::MoveTo(m) => Some(m.seq),
            _ => None,
        }
    }

    /// The sequence number of the request this message answers, if it is a
    /// reply (arrived, verdict, or an error report tied to a request).
    pub fn reply_seq(&self) -> Option<u32> {
        match self {
            Message::Arrived(m) => Some(m.seq),
            Message::Verdict(m) => Some(m.seq),
            Message::Error(m) => m.seq,
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn pose_round_trips_through_isometry() {
        let iso = Isometry3::new(Vector3::new(0.5, -0.25, 1.0), Vector3::new(0.3, -0.2, 1.1));
        let pose = Pose::from(&iso);
        let back = pose.to_isometry().unwrap();
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-5);
    }

    #[test]
    fn pose_component_order_is_xyzw() {
        // 90 degrees about z: q = (0, 0, sin 45, cos 45).
        let iso = Isometry3::new(
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, core::f32::consts::FRAC_PI_2),
        );
        let pose = Pose::from(iso);
        let h = core::f32::consts::FRAC_1_SQRT_2;
        assert!(pose.xyzw[0].abs() < 1e-7 && pose.xyzw[1].abs() < 1e-7);
        assert!((pose.xyzw[2] - h).abs() < 1e-6 && (pose.xyzw[3] - h).abs() < 1e-6);
    }

    #[test]
    fn bad_poses_are_refused_with_the_field() {
        let mut p = Pose::IDENTITY;
        p.xyz[1] = f32::NAN;
        assert_eq!(p.to_isometry(), Err(PoseError::NotFinite { field: "xyz" }));
        let mut p = Pose::IDENTITY;
        p.xyzw[3] = f32::INFINITY;
        assert_eq!(p.to_isometry(), Err(PoseError::NotFinite { field: "xyzw" }));
        let p = Pose {
            xyz: [0.0; 3],
            xyzw: [0.0, 0.0, 0.0, 2.0],
        };
        assert_eq!(p.to_isometry(), Err(PoseError::NotUnit { norm: 2.0 }));
        let p = Pose {
            xyz: [0.0; 3],
            xyzw: [0.0, 0.0, 0.0, 1.0005],
        };
        let iso = p.to_isometry().unwrap();
        assert!((iso.rotation.quaternion().norm() - 1.0).abs() < 1e-6);
    }

    fn classify(target: Option<[f32; 3]>) -> Classify {
        Classify {
            seq: 1,
            pepper_id: 1,
            camera: Pose::IDENTITY,
            target,
        }
    }

    #[test]
    fn the_target_is_checked_and_moved_into_the_camera_frame() {
        // The camera 0.35 m in front of the base looking along +x (its z):
        // x_cam = -y_base, y_cam = -z_base, z_cam = x_base - 0.35.
        let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        let camera = Isometry3::from_parts(
            Translation3::new(0.35, 0.0, 0.9),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        assert_eq!(classify(None).target_in_camera(&camera), Ok(None));
        let local = classify(Some([0.6, 0.02, 0.93]))
            .target_in_camera(&camera)
            .unwrap()
            .unwrap();
        assert!(
            (local - Vector3::new(-0.02, -0.03, 0.25)).norm() < 1e-6,
            "{local}"
        );
        // Behind the camera (a camera-frame point sent as if in the base frame).
        let e = classify(Some([0.0, 0.02, 0.25])).target_in_camera(&camera);
        assert!(
            matches!(e, Err(TargetError::NotInFront { depth_m }) if (depth_m + 0.35).abs() < 1e-6)
        );
        let e = classify(Some([2.5, 0.0, 0.9])).target_in_camera(&camera);
        assert!(matches!(e, Err(TargetError::TooFar { depth_m }) if (depth_m - 2.15).abs() < 1e-5));
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let e = classify(Some([0.6, bad, 0.9])).target_in_camera(&camera);
            assert_eq!(e, Err(TargetError::NotFinite));
        }
        // The limits themselves are accepted (a camera at the origin looking
        // along base z, so that no rounding moves them).
        let origin = Isometry3::identity();
        for depth in [Classify::MIN_TARGET_DEPTH_M, Classify::MAX_TARGET_DEPTH_M] {
            let t = classify(Some([0.1, -0.1, depth]));
            assert!(t.target_in_camera(&origin).is_ok(), "{depth}");
        }
        let t = classify(Some([0.0, 0.0, 0.0]));
        assert!(t.target_in_camera(&origin).is_err());
    }

    #[test]
    fn error_text_is_cut_at_a_char_boundary() {
        // 31 ASCII bytes then a 2-byte char: it does not fit, so it is dropped.
        let text = "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaé";
        let e = ErrorReport::new(None, ErrorCode::INTERNAL, text);
        assert_eq!(e.text.len(), 31);
        let e = ErrorReport::new(Some(3), ErrorCode::UNREACHABLE, "out of reach");
        assert_eq!(e.text.as_str(), "out of reach");
    }

    #[test]
    fn seq_accessors() {
        let m = Message::MoveTo(MoveTo {
            seq: 7,
            viewpoint: 2,
            target: Pose::IDENTITY,
        });
        assert_eq!((m.request_seq(), m.reply_seq()), (Some(7), None));
        let a = Message::Arrived(Arrived {
            seq: 7,
            reached: Pose::IDENTITY,
        });
        assert_eq!((a.request_seq(), a.reply_seq()), (None, Some(7)));
        let e = Message::Error(ErrorReport::new(None, ErrorCode::BUSY, "x"));
        assert_eq!(e.reply_seq(), None);
    }
}
