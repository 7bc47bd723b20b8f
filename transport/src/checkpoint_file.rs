//! The envelope of a checkpoint file (docs/design.md, "Determinism, checkpoints"): what wrote
//! it, for which step and scene, and a checksum, around the solver's own bytes, so that a
//! restart names what is wrong with a file (cut short, bit-flipped, another role's) instead
//! of restoring it silently. The solver's bytes carry its own shape checks (the SEM mesh and
//! BDF order, the particle count).
//!
//! Layout, little-endian: magic `BLCKPT01`, role name length u32 and bytes, step u64, scene
//! hash u64, payload length u64, CRC-32 u32 (of the fields after the magic and the payload),
//! then the payload.

const MAGIC: &[u8; 8] = b"BLCKPT01";

/// What a checkpoint file says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    pub role: String,
    pub step: u64,
    pub scene_hash: u64,
}

/// `payload` in its envelope.
pub fn seal(e: &Envelope, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::with_capacity(payload.len() + 48 + e.role.len());
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&(e.role.len() as u32).to_le_bytes());
    b.extend_from_slice(e.role.as_bytes());
    b.extend_from_slice(&e.step.to_le_bytes());
    b.extend_from_slice(&e.scene_hash.to_le_bytes());
    b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    let crc = checksum(&b[MAGIC.len()..], payload);
    b.extend_from_slice(&crc.to_le_bytes());
    b.extend_from_slice(payload);
    b
}

/// CRC-32 of the header fields after the magic and of the payload.
fn checksum(header: &[u8], payload: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(header);
    h.update(payload);
    h.finalize()
}

/// The envelope and payload of a file's bytes; `Ok((None, bytes))` for a file written before
/// envelopes existed (restored as it is, unchecked). The error says what is wrong.
pub fn open(bytes: &[u8]) -> Result<(Option<Envelope>, &[u8]), String> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Ok((None, bytes));
    }
    let mut at = MAGIC.len();
    let mut take = |n: usize| -> Result<&[u8], String> {
        let got =
            bytes.get(at..at + n).ok_or_else(|| format!("truncated: the header ends after {} bytes", bytes.len()))?;
        at += n;
        Ok(got)
    };
    let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    let role_len = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes")) as usize;
    if role_len > 64 {
        return Err(format!("a role name of {role_len} bytes: the header is corrupted"));
    }
    let role = String::from_utf8(take(role_len)?.to_vec()).map_err(|_| "a role name that is not UTF-8".to_string())?;
    let step = u64_of(take(8)?);
    let scene_hash = u64_of(take(8)?);
    let len = u64_of(take(8)?);
    let header_end = MAGIC.len() + 4 + role_len + 24;
    let crc = u32::from_le_bytes(take(4)?.try_into().expect("4 bytes"));
    let payload = &bytes[at..];
    if payload.len() as u64 != len {
        return Err(format!("truncated or padded: {} bytes of state where the header says {len}", payload.len()));
    }
    let got = checksum(&bytes[MAGIC.len()..header_end], payload);
    if got != crc {
        return Err(format!("checksum mismatch (saved {crc:#010x}, computed {got:#010x}): the file is corrupted"));
    }
    Ok((Some(Envelope { role, step, scene_hash }), payload))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damaged_envelopes_say_what_is_wrong() {
        let e = Envelope { role: "fluid".into(), step: 20000, scene_hash: 0xabc };
        let payload: Vec<u8> = (0..1000u32).flat_map(|i| i.to_le_bytes()).collect();
        let sealed = seal(&e, &payload);
        assert_eq!(open(&sealed).unwrap(), (Some(e), &payload[..]));
        assert!(open(&sealed[..sealed.len() - 1]).unwrap_err().contains("truncated"));
        assert!(open(&sealed[..20]).unwrap_err().contains("truncated"));
        for i in [9, 20, 60, sealed.len() / 2, sealed.len() - 1] {
            let mut flipped = sealed.clone();
            flipped[i] ^= 4;
            // a flip in the role's length is caught before the checksum, as a corrupted header
            assert!(open(&flipped).unwrap_err().contains("corrupted"), "a flip at {i} passed");
        }
        // a file from before envelopes: passed through unchecked
        assert_eq!(open(b"BLSEM001rest").unwrap(), (None, &b"BLSEM001rest"[..]));
    }
}
