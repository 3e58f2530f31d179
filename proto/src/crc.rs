//! CRC-8 SAE J1850 and the E2E checksum built on it.
//!
//! Parameters (CRC catalogue name CRC-8/SAE-J1850): width 8, polynomial 0x1D,
//! init 0xFF, no input or output reflection, xor-out 0xFF, check value of
//! `"123456789"` = 0x4B. These are also the parameters of AUTOSAR's
//! `Crc_CalculateCRC8`.
//!
//! The E2E checksum of a frame is that CRC over the message's 16-bit data ID
//! (low byte, then high byte, as AUTOSAR E2E profile 1 in data-ID mode "both")
//! followed by the frame's bytes 1..len, i.e. every byte but the CRC byte 0.
//! The data ID is never sent; it makes a frame of one message that reaches the
//! decoder under another message's id fail the CRC.
//!
//! Table driven (one 256-byte table built at compile time): no allocation,
//! no branches on data, about one load per byte.

/// The generator polynomial of CRC-8 SAE J1850 (x^8 + x^4 + x^3 + x^2 + 1).
pub const POLY: u8 = 0x1D;
/// Initial register value.
pub const INIT: u8 = 0xFF;
/// Value xor-ed into the register at the end.
pub const XOR_OUT: u8 = 0xFF;

const TABLE: [u8; 256] = make_table();

const fn make_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ POLY
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// Feeds `data` into a raw CRC register (no init, no xor-out applied).
#[inline]
const fn update(mut crc: u8, data: &[u8]) -> u8 {
    let mut i = 0;
    while i < data.len() {
        crc = TABLE[(crc ^ data[i]) as usize];
        i += 1;
    }
    crc
}

/// CRC-8 SAE J1850 of `data`.
#[inline]
pub const fn crc8_sae_j1850(data: &[u8]) -> u8 {
    update(INIT, data) ^ XOR_OUT
}

/// E2E checksum: CRC-8 SAE J1850 over `data_id` (low byte first) followed by
/// `protected`, the frame bytes after the CRC byte.
#[inline]
pub const fn e2e_crc(data_id: u16, protected: &[u8]) -> u8 {
    let [lo, hi] = data_id.to_le_bytes();
    let crc = TABLE[(INIT ^ lo) as usize];
    let crc = TABLE[(crc ^ hi) as usize];
    update(crc, protected) ^ XOR_OUT
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_of_the_catalogue() {
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
    }

    /// Test vectors of AUTOSAR SWS CRC Library, 8-bit SAE J1850.
    #[test]
    fn autosar_crc_library_vectors() {
        let vectors: [(&[u8], u8); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x59),
            (&[0xF2, 0x01, 0x83], 0x37),
            (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
            (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
            (
                &[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF],
                0xCB,
            ),
            (&[0x92, 0x6B, 0x55], 0x8C),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
        ];
        for (data, want) in vectors {
            assert_eq!(crc8_sae_j1850(data), want, "data {data:02x?}");
        }
    }

    /// Bitwise reference, independent of the table.
    fn crc8_bitwise(data: &[u8]) -> u8 {
        let mut crc = INIT;
        for &b in data {
            crc ^= b;
            for _ in 0..8 {
                crc = if crc & 0x80 != 0 {
                    (crc << 1) ^ POLY
                } else {
                    crc << 1
                };
            }
        }
        crc ^ XOR_OUT
    }

    #[test]
    fn e2e_crc_is_the_crc_of_data_id_then_payload() {
        let payload = [0x3A, 0x10, 0x27, 0xF0, 0xD8, 0x00, 0x4E];
        for data_id in [0x0000u16, 0x1A01, 0xFFFF, 0x8001] {
            let mut seq = vec![(data_id & 0xFF) as u8, (data_id >> 8) as u8];
            seq.extend_from_slice(&payload);
            assert_eq!(e2e_crc(data_id, &payload), crc8_bitwise(&seq));
        }
    }

    #[test]
    fn every_single_bit_flip_changes_the_crc() {
        let payload = [0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0xDE];
        let good = e2e_crc(0x1A01, &payload);
        for byte in 0..payload.len() {
            for bit in 0..8 {
                let mut p = payload;
                p[byte] ^= 1 << bit;
                assert_ne!(e2e_crc(0x1A01, &p), good, "byte {byte} bit {bit}");
            }
        }
        // Same payload under another data id must not verify.
        assert_ne!(e2e_crc(0x1A02, &payload), good);
    }
}
