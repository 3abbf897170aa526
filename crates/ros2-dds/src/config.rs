//! Where the participant talks: domain, interface, multicast, peers, and
//! how each maps onto RustDDS 0.15.
//!
//! RustDDS has no switch for "no multicast" and no list of unicast peers.
//! What it has, and what this module uses:
//! - an interface filter (`with_only_networks`, by IP address): only those
//!   interfaces' addresses are announced in discovery and only those send
//!   or join multicast. An interface without the `MULTICAST` flag — `lo` on
//!   Linux — therefore sends no multicast at all: `interface = "lo"` *is*
//!   multicast off. On an interface that has the flag, RustDDS announces
//!   on 239.255.0.1 whatever `multicast` says; [`DdsConfig::participant`]
//!   warns about it.
//! - same-host discovery (`same_host_loopback`): SPDP announcements go to
//!   the well-known unicast discovery ports of participant ids 0.. on
//!   127.0.0.1. That is the peer 127.0.0.1 (what a Cyclone DDS
//!   `<Peer address="127.0.0.1"/>` does), and it is on whenever the peer
//!   list has a loopback address or is empty.
//! - a participant that has heard from another one answers it at the
//!   unicast locators that one announced. So across hosts without
//!   multicast, the *other* side's peer list names this host; a peer
//!   address other than loopback in ours is logged as not reachable by
//!   RustDDS itself.

use std::net::IpAddr;

use ros2_client::dds::rustdds::{DomainParticipant, DomainParticipantBuilder};

use crate::DdsError;

/// The largest domain id whose RTPS ports fit in 16 bits (the ROS 2 limit
/// on Linux is 101 with the default ephemeral port range; 232 is the
/// protocol's).
pub const MAX_DOMAIN_ID: u16 = 232;

/// The DDS participant's settings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DdsConfig {
    /// The DDS domain (ROS 2's `ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// Use only this network interface (its IPv4 addresses) for discovery
    /// and data; `None`: every interface.
    pub interface: Option<String>,
    /// Whether discovery may use multicast (see the module doc for what
    /// RustDDS does with it).
    pub multicast: bool,
    /// Unicast discovery peers.
    pub peers: Vec<IpAddr>,
    /// The ROS 2 node name this participant appears as.
    pub node_name: String,
}

impl Default for DdsConfig {
    fn default() -> DdsConfig {
        DdsConfig {
            domain_id: 0,
            interface: None,
            multicast: true,
            peers: Vec::new(),
            node_name: "hydraview".to_owned(),
        }
    }
}

/// The RTPS UDP ports of a domain (the RTPS 2.x defaults: PB 7400, DG 250,
/// PG 2, d0 0, d1 10, d2 1, d3 11), for firewalls.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtpsPorts {
    /// Discovery multicast (SPDP), every participant of the domain.
    pub discovery_multicast: u16,
    /// User data multicast.
    pub user_multicast: u16,
    /// Discovery unicast of participant id 0; id `n` is this `+ 2n`.
    pub discovery_unicast: u16,
    /// User data unicast of participant id 0; id `n` is this `+ 2n`.
    pub user_unicast: u16,
}

/// The RTPS ports of `domain_id`.
pub const fn rtps_ports(domain_id: u16) -> RtpsPorts {
    let base = 7400 + 250 * domain_id;
    RtpsPorts {
        discovery_multicast: base,
        user_multicast: base + 1,
        discovery_unicast: base + 10,
        user_unicast: base + 11,
    }
}

impl DdsConfig {
    /// The IPv4 addresses of [`Self::interface`], and whether it can
    /// multicast. `None` when no interface is set.
    fn interface_addrs(&self) -> Result<Option<(Vec<IpAddr>, bool)>, DdsError> {
        let Some(name) = &self.interface else {
            return Ok(None);
        };
        let err = |reason: &str| DdsError::Interface {
            name: name.clone(),
            reason: reason.to_owned(),
        };
        let iface = netdev::get_interfaces()
            .into_iter()
            .find(|i| &i.name == name)
            .ok_or_else(|| err("no such interface"))?;
        let addrs: Vec<IpAddr> = iface.ipv4.iter().map(|n| IpAddr::V4(n.addr())).collect();
        if addrs.is_empty() {
            return Err(err(
                "has no IPv4 address (RustDDS's unicast transport is IPv4)",
            ));
        }
        Ok(Some((addrs, iface.is_multicast())))
    }

    /// Creates the participant these settings describe.
    pub fn participant(&self) -> Result<DomainParticipant, DdsError> {
        if self.domain_id > MAX_DOMAIN_ID {
            return Err(DdsError::DomainId(self.domain_id));
        }
        let loopback_peer = self.peers.is_empty() || self.peers.iter().any(IpAddr::is_loopback);
        for p in self.peers.iter().filter(|p| !p.is_loopback()) {
            tracing::warn!(
                "ROS 2 peer {p}: RustDDS 0.15 announces itself by unicast only on this host; \
                 list this host among that peer's own unicast peers (it answers those it hears from)"
            );
        }
        let mut b = DomainParticipantBuilder::new(self.domain_id).same_host_loopback(loopback_peer);
        match self.interface_addrs()? {
            Some((addrs, can_multicast)) => {
                if can_multicast && !self.multicast {
                    tracing::warn!(
                        "ROS 2 interface {}: RustDDS 0.15 sends discovery multicast on an \
                         interface with the MULTICAST flag whatever `multicast` says",
                        self.interface.as_deref().unwrap_or_default()
                    );
                }
                b = b.with_only_networks(addrs);
            }
            None if !self.multicast => tracing::warn!(
                "ROS 2: `multicast = false` without an `interface`: RustDDS 0.15 still \
                 announces on every multicast-capable interface; set `interface`"
            ),
            None => {}
        }
        b.build().map_err(|e| DdsError::dds("DDS participant", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_of_domains_0_and_42() {
        assert_eq!(
            rtps_ports(0),
            RtpsPorts {
                discovery_multicast: 7400,
                user_multicast: 7401,
                discovery_unicast: 7410,
                user_unicast: 7411
            }
        );
        assert_eq!(rtps_ports(42).discovery_unicast, 17910);
        // The largest domain still fits: participant id 0's user port.
        assert_eq!(rtps_ports(MAX_DOMAIN_ID).user_unicast, 65411);
    }

    #[test]
    fn unknown_interface_and_domain_are_errors() {
        let c = DdsConfig {
            interface: Some("no-such-if0".into()),
            ..DdsConfig::default()
        };
        assert!(matches!(c.participant(), Err(DdsError::Interface { .. })));
        let c = DdsConfig {
            domain_id: 233,
            ..DdsConfig::default()
        };
        assert!(matches!(c.participant(), Err(DdsError::DomainId(233))));
    }
}
