//! HMAC-SHA256 request signing, so a receiver can check that a webhook came from this daemon and
//! was not replayed.
//!
//! The signed message is `"{timestamp}.{body}"` where `timestamp` is the value of the
//! `X-Bridgewatch-Timestamp` header (Unix seconds) and `body` the exact bytes sent. The header
//! `X-Bridgewatch-Signature` carries `sha256=<lower-case hex>`. A receiver recomputes the HMAC,
//! compares in constant time and rejects timestamps older than its tolerance (e.g. 5 minutes).

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

/// Header with the Unix-seconds timestamp that is part of the signed message.
pub const TIMESTAMP_HEADER: &str = "X-Bridgewatch-Timestamp";
/// Header with `sha256=<hex>`.
pub const SIGNATURE_HEADER: &str = "X-Bridgewatch-Signature";
/// Header with the outbox row id (stable across retries: use it to deduplicate).
pub const DELIVERY_HEADER: &str = "X-Bridgewatch-Delivery";

/// `sha256=<hex>` of HMAC-SHA256(secret, "{timestamp}.{body}").
pub fn signature(secret: &[u8], timestamp: i64, body: &[u8]) -> String {
    let mut mac = Hmac::<Sha256>::new_from_slice(secret).expect("HMAC takes keys of any length");
    mac.update(timestamp.to_string().as_bytes());
    mac.update(b".");
    mac.update(body);
    format!("sha256={}", hex::encode(mac.finalize().into_bytes()))
}

/// Checks a signature header value in constant time.
pub fn verify(secret: &[u8], timestamp: i64, body: &[u8], header: &str) -> bool {
    let Some(hex_sig) = header.strip_prefix("sha256=") else {
        return false;
    };
    let Ok(bytes) = hex::decode(hex_sig) else {
        return false;
    };
    let mut mac = Hmac::<Sha256>::new_from_slice(secret).expect("HMAC takes keys of any length");
    mac.update(timestamp.to_string().as_bytes());
    mac.update(b".");
    mac.update(body);
    mac.verify_slice(&bytes).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc4231_case_2_through_our_framing() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?" →
        // 5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843.
        // With timestamp framing we cannot feed that data directly, so check the primitive the
        // same way the module uses it.
        let mut mac = Hmac::<Sha256>::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        assert_eq!(
            hex::encode(mac.finalize().into_bytes()),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
        let s = signature(b"k", 1_700_000_000, b"{}");
        assert!(verify(b"k", 1_700_000_000, b"{}", &s));
        assert!(!verify(b"k", 1_700_000_001, b"{}", &s));
        assert!(!verify(b"other", 1_700_000_000, b"{}", &s));
        assert!(!verify(b"k", 1_700_000_000, b"{} ", &s));
        assert!(!verify(b"k", 1_700_000_000, b"{}", "sha1=00"));
    }
}
