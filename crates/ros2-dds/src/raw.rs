//! Already-encoded CDR in and out of RustDDS.
//!
//! RustDDS's writers serialize through a [`SerializerAdapter`]; the usual
//! one runs serde's CDR serializer over the value. HydraView's messages
//! are encoded once by `ros2-msgs` for all its outputs, so [`RawCdrAdapter`]
//! hands RustDDS the encoded body as it is (a reference-counted [`Bytes`],
//! no copy) and RustDDS prefixes the `CDR_LE` encapsulation it declares.
//! Read the other way, it keeps the payload's bytes for a decoder of ours.

use ros2_client::dds::rustdds::bytes::Bytes;
use ros2_client::dds::rustdds::no_key::{
    Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter,
};
use ros2_client::dds::rustdds::RepresentationIdentifier;

/// The encapsulation header `ros2-msgs` writes (plain CDR, little-endian).
const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// One message's CDR body: the bytes after the 4-byte encapsulation header.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawCdr(pub Bytes);

impl RawCdr {
    /// The body of a whole CDR message as `ros2-msgs` writes it (`00 01 00
    /// 00` header, then the body), without copying it. `None` for anything
    /// else (another encapsulation, or shorter than the header).
    pub fn from_message(message: Vec<u8>) -> Option<RawCdr> {
        if message.get(..4) != Some(&CDR_LE_HEADER[..]) {
            return None;
        }
        Some(RawCdr(Bytes::from(message).slice(4..)))
    }

    /// The whole message again, header included, as `ros2-msgs` decoders
    /// take it.
    pub fn to_message(&self) -> Vec<u8> {
        let mut m = Vec::with_capacity(4 + self.0.len());
        m.extend_from_slice(&CDR_LE_HEADER);
        m.extend_from_slice(&self.0);
        m
    }
}

/// Never happens: passing bytes through cannot fail.
#[derive(Debug, thiserror::Error)]
#[error("raw CDR adapter")]
pub struct RawCdrError;

/// The serializer/deserializer adapter for [`RawCdr`]: plain CDR,
/// little-endian, bytes passed through.
pub struct RawCdrAdapter;

impl SerializerAdapter<RawCdr> for RawCdrAdapter {
    type Error = RawCdrError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &RawCdr) -> Result<Bytes, RawCdrError> {
        Ok(value.0.clone())
    }
}

impl DeserializerAdapter<RawCdr> for RawCdrAdapter {
    type Error = RawCdrError;
    type Decoded = RawCdr;

    // XCDR1 little-endian only: `ros2-msgs` decodes that layout (XCDR2
    // aligns 8-byte values to 4, a different layout). ROS 2 publishers
    // write XCDR1.
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[RepresentationIdentifier::CDR_LE]
    }

    fn transform_decoded(decoded: RawCdr) -> RawCdr {
        decoded
    }
}

/// Copies a received payload.
#[derive(Clone)]
pub struct RawCdrDecoder;

impl<'de> Decode<'de, RawCdr> for RawCdrDecoder {
    type Error = RawCdrError;

    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        _encoding: RepresentationIdentifier,
    ) -> Result<RawCdr, RawCdrError> {
        Ok(RawCdr(Bytes::copy_from_slice(input_bytes)))
    }
}

impl DefaultDecoder<RawCdr> for RawCdrAdapter {
    type Decoder = RawCdrDecoder;
    const DECODER: RawCdrDecoder = RawCdrDecoder;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_is_the_message_without_its_header_and_back() {
        let m = vec![0, 1, 0, 0, 9, 8, 7];
        let raw = RawCdr::from_message(m.clone()).unwrap();
        assert_eq!(&raw.0[..], &[9, 8, 7]);
        assert_eq!(raw.to_message(), m);
        assert_eq!(&RawCdrAdapter::to_bytes(&raw).unwrap()[..], &[9, 8, 7]);
    }

    #[test]
    fn other_encapsulations_are_refused() {
        assert_eq!(RawCdr::from_message(vec![0, 0, 0, 0, 1]), None);
        assert_eq!(RawCdr::from_message(vec![0, 1]), None);
    }
}
