//! Requests as they arrive on the wire, made safe for the codec before it decodes them.
//!
//! tokio-modbus 0.17's request decoder trusts a frame's counts: a Write Multiple Coils (FC15)
//! whose quantity exceeds its bytes indexes past them (a panic, found by `fuzz/`'s `modbus`
//! target), and FC16 and FC23 compute `quantity × 2` as u16 (an overflow). [`FrameFilter`]
//! sits between the TCP stream and the codec: it cuts the byte stream into Modbus TCP frames
//! (MBAP header, then the PDU its length names) and rewrites a multiple-write whose quantity,
//! byte count and length disagree into the same function with nothing to write — which the
//! service answers as a real device answers a bad count (exception 03 for FC16, 01 for the
//! functions the map does not serve). Everything else passes unchanged, byte for byte. A
//! length no Modbus frame can have (0, or a PDU over 253 bytes) ends the connection, as a
//! frame the codec cannot decode does.

/// Bytes of the MBAP header (transaction, protocol, length, unit id).
const MBAP: usize = 7;
/// Largest PDU Modbus allows.
const MAX_PDU: usize = 253;

/// A header whose length no Modbus frame can have: the stream cannot be cut into frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadLength(pub u16);

impl std::fmt::Display for BadLength {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "MBAP length {} (a frame holds 2 to {} bytes after the header's length field)",
            self.0,
            MAX_PDU + 1
        )
    }
}

impl std::error::Error for BadLength {}

/// Cuts an incoming byte stream into frames and sanitises them.
#[derive(Debug, Default)]
pub struct FrameFilter {
    pending: Vec<u8>,
}

impl FrameFilter {
    /// A filter at the start of a connection.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes bytes read from the client; returns the bytes to hand to the codec (complete
    /// frames, sanitised; a frame is held back until all of it has arrived), or the length
    /// that makes the stream unreadable.
    pub fn push(&mut self, bytes: &[u8]) -> Result<Vec<u8>, BadLength> {
        self.pending.extend_from_slice(bytes);
        let mut out = Vec::with_capacity(self.pending.len());
        loop {
            if self.pending.len() < MBAP {
                break;
            }
            let len = u16::from_be_bytes([self.pending[4], self.pending[5]]) as usize;
            if len < 2 || len - 1 > MAX_PDU {
                return Err(BadLength(len as u16));
            }
            let total = MBAP - 1 + len;
            if self.pending.len() < total {
                break;
            }
            let frame: Vec<u8> = self.pending.drain(..total).collect();
            out.extend(sanitise(frame));
        }
        Ok(out)
    }
}

/// One complete frame (MBAP header + PDU), rewritten when its counts disagree.
fn sanitise(frame: Vec<u8>) -> Vec<u8> {
    let pdu = &frame[MBAP..];
    let Some(&function) = pdu.first() else {
        return frame;
    };
    let byte = |i: usize| pdu.get(i).copied().map(u32::from);
    let word = |i: usize| Some((byte(i)? << 8) | byte(i + 1)?);
    // (offset of the write quantity, offset of the byte count, bytes per written item)
    let layout = match function {
        0x0F => (3, 5, 0), // coils: byte count = ceil(quantity / 8)
        0x10 => (3, 5, 2),
        0x17 => (7, 9, 2),
        _ => return frame,
    };
    let (q_at, count_at, per_item) = layout;
    let consistent = (|| {
        let quantity = word(q_at)?;
        let count = byte(count_at)?;
        let want = if per_item == 0 {
            quantity.div_ceil(8)
        } else {
            quantity * per_item
        };
        Some(count == want && pdu.len() == count_at + 1 + count as usize)
    })()
    .unwrap_or(false);
    if consistent {
        return frame;
    }
    // The same function with a quantity of 0 and no data: decodes safely, and is refused by
    // the service with the exception a bad count deserves.
    let mut fixed_pdu: Vec<u8> = pdu.iter().copied().take(q_at).collect();
    fixed_pdu.resize(q_at, 0);
    fixed_pdu.extend_from_slice(&[0, 0, 0]);
    let mut out = frame[..MBAP].to_vec();
    let len = (fixed_pdu.len() + 1) as u16;
    out[4..6].copy_from_slice(&len.to_be_bytes());
    out.extend(fixed_pdu);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(pdu: &[u8]) -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend_from_slice(&((pdu.len() + 1) as u16).to_be_bytes());
        v.push(1);
        v.extend_from_slice(pdu);
        v
    }

    #[test]
    fn good_frames_pass_byte_for_byte_even_split_anywhere() {
        let stream = [
            frame(&[0x03, 0, 0, 0, 39]),
            frame(&[0x10, 0, 200, 0, 2, 4, 0, 1, 0, 2]),
            frame(&[0x0F, 0, 0, 0, 9, 2, 0xFF, 1]),
            frame(&[0x17, 0, 0, 0, 1, 0, 200, 0, 1, 2, 0, 7]),
        ]
        .concat();
        for cut in 0..stream.len() {
            let mut f = FrameFilter::new();
            let mut out = f.push(&stream[..cut]).unwrap();
            out.extend(f.push(&stream[cut..]).unwrap());
            assert_eq!(out, stream, "cut at {cut}");
        }
    }

    #[test]
    fn counts_that_disagree_become_an_empty_write_of_the_same_function() {
        let mut f = FrameFilter::new();
        // FC15: 200 coils announced, one byte sent (the decoder's panic).
        assert_eq!(
            f.push(&frame(&[0x0F, 0, 5, 0, 200, 1, 0xFF])),
            Ok(frame(&[0x0F, 0, 5, 0, 0, 0]))
        );
        // FC16: 0x8000 registers (quantity × 2 overflows u16).
        assert_eq!(
            f.push(&frame(&[0x10, 0, 200, 0x80, 0, 0])),
            Ok(frame(&[0x10, 0, 200, 0, 0, 0]))
        );
        // FC16 cut short, FC23 with a wrong byte count.
        assert_eq!(
            f.push(&frame(&[0x10, 0, 200])),
            Ok(frame(&[0x10, 0, 200, 0, 0, 0]))
        );
        assert_eq!(
            f.push(&frame(&[0x17, 0, 0, 0, 1, 0, 200, 0, 1, 5, 0, 7])),
            Ok(frame(&[0x17, 0, 0, 0, 1, 0, 200, 0, 0, 0]))
        );
    }

    #[test]
    fn lengths_no_frame_can_have_end_the_stream() {
        for len in [0u16, 1, 255, 0xFFFF] {
            let mut f = FrameFilter::new();
            let [hi, lo] = len.to_be_bytes();
            assert_eq!(f.push(&[0, 1, 0, 0, hi, lo, 1]), Err(BadLength(len)));
        }
        // The largest frame Modbus allows passes.
        let big = frame(&[0x41; 253]);
        assert_eq!(FrameFilter::new().push(&big), Ok(big));
    }
}
