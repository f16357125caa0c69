//! A remote member's life as its own host sees it (issue 23, item 3): the member's
//! host's tunnel (`seat-tunnel --member-host`) watches the member's iceoryx2 node and
//! says, over the link ([`crate::names::Stream::MemberState`]), when it is alive and
//! when its process died. The plant's host has no pidfd of a remote member (its pid is
//! another host's), so without this a remote controller's death looks like a cut cable.

use iceoryx2::prelude::*;

/// The member's node is alive (first seen, or a restarted member's new node).
pub const MEMBER_ALIVE: u32 = 0;
/// The member's node is dead: its process ended without leaving (SIGKILL, a crash).
pub const MEMBER_DIED: u32 = 1;

/// member's host → bridge: one change of a remote member's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("seat-hil/MemberState/v1")]
#[repr(C)]
pub struct MemberState {
    /// Role: 0 plant, 1 controller, 2 excitation (`ports::Role`).
    pub role: u32,
    /// [`MEMBER_ALIVE`] or [`MEMBER_DIED`].
    pub state: u32,
    /// The member's pid on its own host.
    pub pid: u32,
    /// Changes announced so far by this tunnel (1 for the first), so a lost one shows.
    pub seq: u32,
    /// When the tunnel saw the change, its host's CLOCK_MONOTONIC ns (another clock
    /// than the plant's: for the record, not for arithmetic with plant stamps).
    pub seen_ns: u64,
}
