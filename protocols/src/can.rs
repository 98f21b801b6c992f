//! CAN frame value types, shared by the text codecs above this module (slcan, candump,
//! socketcand).
//!
//! The types are plain values: no allocation, no I/O, and every constructor validates its input
//! and returns a typed [`CanError`] instead of panicking. A value of these types is therefore
//! always a frame that can exist on a bus:
//!
//! * [`CanId`]: an 11-bit standard or 29-bit extended identifier.
//! * [`CanFrame`]: a classic CAN frame (data, remote or error frame), payload stored inline.
//! * [`CanFdFrame`]: a CAN FD frame with up to 64 bytes and the BRS/ESI flags.
//! * [`AnyFrame`]: either of the two, for formats that carry both.

use thiserror::Error;

/// Largest standard (11-bit) identifier.
pub const SFF_MAX: u32 = 0x7FF;
/// Largest extended (29-bit) identifier, and the mask of an error frame's class bits.
pub const EFF_MAX: u32 = 0x1FFF_FFFF;
/// SocketCAN's error-frame flag in a raw `can_id` (bit 29).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Payload capacity of a classic CAN frame.
pub const CAN_MAX_DLEN: usize = 8;
/// Payload capacity of a CAN FD frame.
pub const CANFD_MAX_DLEN: usize = 64;

/// The payload lengths a CAN FD frame can have, indexed by DLC (0..=15).
const FD_LENGTHS: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// Why a frame or identifier could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CanError {
    /// A standard identifier above 0x7FF.
    #[error("standard CAN id {0:#x} does not fit in 11 bits")]
    StandardIdTooLarge(u32),
    /// An extended identifier (or error class) above 0x1FFF_FFFF.
    #[error("extended CAN id {0:#x} does not fit in 29 bits")]
    ExtendedIdTooLarge(u32),
    /// More than 8 bytes for a classic frame.
    #[error("{0} data bytes do not fit in a classic CAN frame (max 8)")]
    DataTooLong(usize),
    /// A remote frame's DLC above 8.
    #[error("remote frame DLC {0} is above 8")]
    DlcTooLarge(u8),
    /// A CAN FD payload length that no DLC encodes (valid: 0..=8, 12, 16, 20, 24, 32, 48, 64).
    #[error("{0} bytes is not a valid CAN FD payload length")]
    InvalidFdLength(usize),
}

/// Maps a CAN FD payload length to its DLC, if the length is one a DLC encodes.
pub fn fd_len_to_dlc(len: usize) -> Option<u8> {
    FD_LENGTHS
        .iter()
        .position(|&l| usize::from(l) == len)
        .map(|dlc| dlc as u8)
}

/// Maps a DLC (0..=15) to the CAN FD payload length; `None` above 15.
pub fn fd_dlc_to_len(dlc: u8) -> Option<usize> {
    FD_LENGTHS.get(usize::from(dlc)).map(|&l| usize::from(l))
}

/// A CAN identifier: 11-bit standard or 29-bit extended. The value is validated on construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CanId {
    raw: u32,
    extended: bool,
}

impl CanId {
    /// An 11-bit standard identifier.
    pub const fn standard(id: u32) -> Result<Self, CanError> {
        if id > SFF_MAX {
            return Err(CanError::StandardIdTooLarge(id));
        }
        Ok(CanId {
            raw: id,
            extended: false,
        })
    }

    /// A 29-bit extended identifier.
    pub const fn extended(id: u32) -> Result<Self, CanError> {
        if id > EFF_MAX {
            return Err(CanError::ExtendedIdTooLarge(id));
        }
        Ok(CanId {
            raw: id,
            extended: true,
        })
    }

    /// The identifier's numeric value, without any flag bits.
    pub const fn raw(self) -> u32 {
        self.raw
    }

    /// Whether this is a 29-bit extended identifier.
    pub const fn is_extended(self) -> bool {
        self.extended
    }
}

/// What a classic frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Kind {
    Data,
    Remote,
    Error,
}

/// A classic CAN frame: data, remote (RTR) or error frame, with its payload stored inline.
///
/// * Data frame: an identifier and 0..=8 bytes.
/// * Remote frame: an identifier and a DLC (0..=8), no payload.
/// * Error frame (SocketCAN's `CAN_ERR_FLAG`): a 29-bit error class and exactly 8 data bytes;
///   [`CanFrame::id`] returns the class as an extended id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    kind: Kind,
    len: u8,
    data: [u8; CAN_MAX_DLEN],
}

impl CanFrame {
    /// A data frame with `data.len()` bytes (0..=8).
    pub fn new_data(id: CanId, data: &[u8]) -> Result<Self, CanError> {
        if data.len() > CAN_MAX_DLEN {
            return Err(CanError::DataTooLong(data.len()));
        }
        let mut buf = [0u8; CAN_MAX_DLEN];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            kind: Kind::Data,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A remote (RTR) frame requesting `dlc` bytes (0..=8).
    pub fn new_remote(id: CanId, dlc: u8) -> Result<Self, CanError> {
        if usize::from(dlc) > CAN_MAX_DLEN {
            return Err(CanError::DlcTooLarge(dlc));
        }
        Ok(CanFrame {
            id,
            kind: Kind::Remote,
            len: dlc,
            data: [0; CAN_MAX_DLEN],
        })
    }

    /// An error frame with the 29-bit error `class` (the `can_id` bits under `CAN_ERR_MASK`)
    /// and the 8 bytes of error detail.
    pub fn new_error(class: u32, data: [u8; CAN_MAX_DLEN]) -> Result<Self, CanError> {
        Ok(CanFrame {
            id: CanId::extended(class)?,
            kind: Kind::Error,
            len: CAN_MAX_DLEN as u8,
            data,
        })
    }

    /// The identifier (for an error frame: its class bits, as an extended id).
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The payload; empty for a remote frame.
    pub fn data(&self) -> &[u8] {
        match self.kind {
            Kind::Remote => &[],
            _ => &self.data[..usize::from(self.len)],
        }
    }

    /// The DLC: payload length, or the requested length of a remote frame.
    pub fn dlc(&self) -> u8 {
        self.len
    }

    /// Whether this is a remote transmission request.
    pub fn is_remote(&self) -> bool {
        self.kind == Kind::Remote
    }

    /// Whether this is an error frame.
    pub fn is_error(&self) -> bool {
        self.kind == Kind::Error
    }

    /// The SocketCAN `can_id` word: identifier plus the EFF (bit 31), RTR (bit 30) and ERR
    /// (bit 29) flags.
    pub fn socketcan_id(&self) -> u32 {
        match self.kind {
            Kind::Error => self.id.raw | CAN_ERR_FLAG,
            Kind::Remote | Kind::Data => {
                let mut id = self.id.raw;
                if self.id.extended {
                    id |= 0x8000_0000;
                }
                if self.kind == Kind::Remote {
                    id |= 0x4000_0000;
                }
                id
            }
        }
    }
}

/// A CAN FD frame: up to 64 bytes (lengths a DLC can encode) and the BRS/ESI flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFdFrame {
    id: CanId,
    len: u8,
    brs: bool,
    esi: bool,
    data: [u8; CANFD_MAX_DLEN],
}

impl CanFdFrame {
    /// A CAN FD frame. `data.len()` must be one of 0..=8, 12, 16, 20, 24, 32, 48, 64.
    pub fn new(id: CanId, data: &[u8], brs: bool, esi: bool) -> Result<Self, CanError> {
        if fd_len_to_dlc(data.len()).is_none() {
            return Err(CanError::InvalidFdLength(data.len()));
        }
        let mut buf = [0u8; CANFD_MAX_DLEN];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFdFrame {
            id,
            len: data.len() as u8,
            brs,
            esi,
            data: buf,
        })
    }

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The payload.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The DLC (0..=15) that encodes this payload length.
    pub fn dlc(&self) -> u8 {
        fd_len_to_dlc(usize::from(self.len)).unwrap_or(15)
    }

    /// Bit rate switch: the data phase used the faster bit rate.
    pub fn brs(&self) -> bool {
        self.brs
    }

    /// Error state indicator: the sender was error-passive.
    pub fn esi(&self) -> bool {
        self.esi
    }
}

/// A classic or CAN FD frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AnyFrame {
    /// Classic CAN (data, remote or error).
    Classic(CanFrame),
    /// CAN FD.
    Fd(CanFdFrame),
}

impl AnyFrame {
    /// The identifier of either kind.
    pub fn id(&self) -> CanId {
        match self {
            AnyFrame::Classic(f) => f.id(),
            AnyFrame::Fd(f) => f.id(),
        }
    }

    /// The payload of either kind.
    pub fn data(&self) -> &[u8] {
        match self {
            AnyFrame::Classic(f) => f.data(),
            AnyFrame::Fd(f) => f.data(),
        }
    }
}

impl From<CanFrame> for AnyFrame {
    fn from(f: CanFrame) -> Self {
        AnyFrame::Classic(f)
    }
}

impl From<CanFdFrame> for AnyFrame {
    fn from(f: CanFdFrame) -> Self {
        AnyFrame::Fd(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_limits() {
        assert_eq!(CanId::standard(0x7FF).unwrap().raw(), 0x7FF);
        assert_eq!(
            CanId::standard(0x800),
            Err(CanError::StandardIdTooLarge(0x800))
        );
        assert!(CanId::extended(EFF_MAX).unwrap().is_extended());
        assert_eq!(
            CanId::extended(0x2000_0000),
            Err(CanError::ExtendedIdTooLarge(0x2000_0000))
        );
    }

    #[test]
    fn classic_frames() {
        let id = CanId::standard(0x123).unwrap();
        let f = CanFrame::new_data(id, &[1, 2, 3]).unwrap();
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.dlc(), 3);
        assert!(!f.is_remote() && !f.is_error());
        assert_eq!(f.socketcan_id(), 0x123);
        assert_eq!(
            CanFrame::new_data(id, &[0; 9]),
            Err(CanError::DataTooLong(9))
        );

        let r = CanFrame::new_remote(CanId::extended(0x1234_5678).unwrap(), 5).unwrap();
        assert!(r.is_remote());
        assert_eq!(r.dlc(), 5);
        assert!(r.data().is_empty());
        assert_eq!(r.socketcan_id(), 0xC000_0000 | 0x1234_5678);
        assert_eq!(CanFrame::new_remote(id, 9), Err(CanError::DlcTooLarge(9)));

        let e = CanFrame::new_error(0x80, [0, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        assert!(e.is_error());
        assert_eq!(e.socketcan_id(), 0x2000_0080);
        assert_eq!(e.data().len(), 8);
    }

    #[test]
    fn fd_lengths() {
        assert_eq!(fd_len_to_dlc(12), Some(9));
        assert_eq!(fd_len_to_dlc(13), None);
        assert_eq!(fd_dlc_to_len(15), Some(64));
        assert_eq!(fd_dlc_to_len(16), None);
        let id = CanId::standard(1).unwrap();
        let f = CanFdFrame::new(id, &[7; 48], true, false).unwrap();
        assert_eq!(f.dlc(), 14);
        assert!(f.brs() && !f.esi());
        assert_eq!(
            CanFdFrame::new(id, &[0; 9], false, false),
            Err(CanError::InvalidFdLength(9))
        );
    }
}
