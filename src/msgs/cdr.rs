//! CDR (little-endian, XCDR1) encoding as ROS 2 uses it on DDS and in rosbag2.

use byteorder::LittleEndian;
use serde::de::DeserializeOwned;
use serde::Serialize;

/// The encapsulation header of little-endian plain CDR (`CDR_LE`).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// The encapsulation header of big-endian plain CDR (`CDR_BE`).
pub const CDR_BE_HEADER: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// What can go wrong turning bytes into a message.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Fewer than the 4 bytes of the encapsulation header.
    #[error("CDR payload of {0} bytes is shorter than its 4-byte header")]
    TooShort(usize),
    /// An encapsulation kind other than plain CDR.
    #[error("unsupported CDR encapsulation {0:02x?}")]
    UnsupportedEncapsulation([u8; 2]),
    /// The body does not decode as the expected type.
    #[error("CDR body does not decode: {0}")]
    Decode(String),
    /// The message could not be encoded.
    #[error("CDR encoding failed: {0}")]
    Encode(String),
}

/// Encodes a message with the 4-byte little-endian encapsulation header, as `serialize_message`
/// of rclpy and rosbag2 do.
pub fn to_payload<T: Serialize>(message: &T) -> Result<Vec<u8>, CdrError> {
    let body = cdr_encoding::to_vec::<T, LittleEndian>(message).map_err(|e| CdrError::Encode(e.to_string()))?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE_HEADER);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Decodes a payload that starts with a CDR encapsulation header (either byte order).
pub fn from_payload<T: DeserializeOwned>(payload: &[u8]) -> Result<T, CdrError> {
    if payload.len() < 4 {
        return Err(CdrError::TooShort(payload.len()));
    }
    let body = &payload[4..];
    match [payload[0], payload[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        other => return Err(CdrError::UnsupportedEncapsulation(other)),
    }
    .map(|(value, _)| value)
    .map_err(|e| CdrError::Decode(e.to_string()))
}
