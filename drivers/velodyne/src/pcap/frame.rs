//! Link layer, IPv4 and UDP headers of one captured frame, parsed pure.

use std::net::{Ipv4Addr, SocketAddrV4};

use super::LinkType;

const ETHERTYPE_IPV4: u16 = 0x0800;
const ETHERTYPE_IPV6: u16 = 0x86DD;
const ETHERTYPE_VLAN: u16 = 0x8100;
const ETHERTYPE_QINQ: u16 = 0x88A8;
/// Pre-standard 802.1ad outer tag, still emitted by some switches.
const ETHERTYPE_QINQ_OLD: u16 = 0x9100;
const IP_PROTO_UDP: u8 = 17;
const UDP_HEADER_LEN: usize = 8;

/// What one frame turned out to be.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Frame<'a> {
    /// A complete, unfragmented IPv4/UDP datagram.
    Udp {
        src: SocketAddrV4,
        dst: SocketAddrV4,
        payload: &'a [u8],
    },
    /// Anything else, and why it was skipped.
    Skip(SkipReason),
}

/// Why a frame yielded no datagram; each reason has a counter in
/// [`super::PcapStats`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SkipReason {
    UnknownLink,
    NonIp,
    Ipv6,
    NonUdp,
    Fragment,
    Truncated,
    Malformed,
}

/// Parses one frame captured on `link`.
pub(crate) fn parse(link: LinkType, frame: &[u8]) -> Frame<'_> {
    match link {
        LinkType::ETHERNET => {
            if frame.len() < 14 {
                return Frame::Skip(SkipReason::Truncated);
            }
            ethertype_payload(u16::from_be_bytes([frame[12], frame[13]]), &frame[14..])
        }
        LinkType::LINUX_SLL => {
            if frame.len() < 16 {
                return Frame::Skip(SkipReason::Truncated);
            }
            ethertype_payload(u16::from_be_bytes([frame[14], frame[15]]), &frame[16..])
        }
        LinkType::LINUX_SLL2 => {
            if frame.len() < 20 {
                return Frame::Skip(SkipReason::Truncated);
            }
            ethertype_payload(u16::from_be_bytes([frame[0], frame[1]]), &frame[20..])
        }
        LinkType::RAW | LinkType::IPV4 => match frame.first().map(|b| b >> 4) {
            Some(4) => ipv4(frame),
            Some(6) => Frame::Skip(SkipReason::Ipv6),
            Some(_) => Frame::Skip(SkipReason::Malformed),
            None => Frame::Skip(SkipReason::Truncated),
        },
        LinkType::IPV6 => Frame::Skip(SkipReason::Ipv6),
        LinkType::NULL | LinkType::LOOP => {
            if frame.len() < 4 {
                return Frame::Skip(SkipReason::Truncated);
            }
            // NULL stores the address family in the capturing host's byte
            // order, LOOP in network order; AF_INET is 2 everywhere and the
            // BSDs disagree on AF_INET6 (24, 28 or 30), so accept either
            // order.
            let b = [frame[0], frame[1], frame[2], frame[3]];
            let family = u32::from_le_bytes(b).min(u32::from_be_bytes(b));
            match family {
                2 => ipv4(&frame[4..]),
                10 | 24 | 28 | 30 => Frame::Skip(SkipReason::Ipv6),
                _ => Frame::Skip(SkipReason::NonIp),
            }
        }
        _ => Frame::Skip(SkipReason::UnknownLink),
    }
}

/// Follows 802.1Q / 802.1ad tags (any depth) to the network layer.
fn ethertype_payload(mut ethertype: u16, mut rest: &[u8]) -> Frame<'_> {
    while matches!(
        ethertype,
        ETHERTYPE_VLAN | ETHERTYPE_QINQ | ETHERTYPE_QINQ_OLD
    ) {
        if rest.len() < 4 {
            return Frame::Skip(SkipReason::Truncated);
        }
        ethertype = u16::from_be_bytes([rest[2], rest[3]]);
        rest = &rest[4..];
    }
    match ethertype {
        ETHERTYPE_IPV4 => ipv4(rest),
        ETHERTYPE_IPV6 => Frame::Skip(SkipReason::Ipv6),
        _ => Frame::Skip(SkipReason::NonIp),
    }
}

fn ipv4(p: &[u8]) -> Frame<'_> {
    if p.len() < 20 {
        return Frame::Skip(SkipReason::Truncated);
    }
    if p[0] >> 4 != 4 {
        return Frame::Skip(SkipReason::Malformed);
    }
    let header_len = usize::from(p[0] & 0x0F) * 4;
    let total_len = usize::from(u16::from_be_bytes([p[2], p[3]]));
    if header_len < 20 || total_len < header_len {
        return Frame::Skip(SkipReason::Malformed);
    }
    if p.len() < header_len {
        return Frame::Skip(SkipReason::Truncated);
    }
    let flags_frag = u16::from_be_bytes([p[6], p[7]]);
    let more_fragments = flags_frag & 0x2000 != 0;
    let frag_offset = flags_frag & 0x1FFF;
    if more_fragments || frag_offset != 0 {
        return Frame::Skip(SkipReason::Fragment);
    }
    if p[9] != IP_PROTO_UDP {
        return Frame::Skip(SkipReason::NonUdp);
    }
    if p.len() < total_len {
        return Frame::Skip(SkipReason::Truncated);
    }
    let src_ip = Ipv4Addr::new(p[12], p[13], p[14], p[15]);
    let dst_ip = Ipv4Addr::new(p[16], p[17], p[18], p[19]);
    // Bytes past the IP total length are link padding (Ethernet minimum
    // frame size, FCS), not payload.
    let udp = &p[header_len..total_len];
    if udp.len() < UDP_HEADER_LEN {
        return Frame::Skip(SkipReason::Malformed);
    }
    let udp_len = usize::from(u16::from_be_bytes([udp[4], udp[5]]));
    if udp_len < UDP_HEADER_LEN || udp_len > udp.len() {
        return Frame::Skip(SkipReason::Malformed);
    }
    Frame::Udp {
        src: SocketAddrV4::new(src_ip, u16::from_be_bytes([udp[0], udp[1]])),
        dst: SocketAddrV4::new(dst_ip, u16::from_be_bytes([udp[2], udp[3]])),
        payload: &udp[UDP_HEADER_LEN..udp_len],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An IPv4 header (no checksum: the reader does not verify it, since
    /// captures taken on the sending host carry offloaded, unset ones).
    fn ipv4_udp(options: &[u8], flags_frag: u16, proto: u8, payload: &[u8]) -> Vec<u8> {
        assert_eq!(options.len() % 4, 0);
        let ihl = 5 + options.len() / 4;
        let total = ihl * 4 + 8 + payload.len();
        let mut p = vec![(0x40 | ihl) as u8, 0];
        p.extend_from_slice(&(total as u16).to_be_bytes());
        p.extend_from_slice(&[0, 1]);
        p.extend_from_slice(&flags_frag.to_be_bytes());
        p.extend_from_slice(&[64, proto, 0, 0, 192, 168, 1, 201, 255, 255, 255, 255]);
        p.extend_from_slice(options);
        p.extend_from_slice(&2368u16.to_be_bytes());
        p.extend_from_slice(&2369u16.to_be_bytes());
        p.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
        p.extend_from_slice(&[0, 0]);
        p.extend_from_slice(payload);
        p
    }

    fn expect_udp(f: Frame<'_>, payload: &[u8]) {
        match f {
            Frame::Udp {
                src,
                dst,
                payload: got,
            } => {
                assert_eq!(src, "192.168.1.201:2368".parse().unwrap());
                assert_eq!(dst, "255.255.255.255:2369".parse().unwrap());
                assert_eq!(got, payload);
            }
            other => panic!("expected UDP, got {other:?}"),
        }
    }

    #[test]
    fn ipv4_options_are_skipped_by_ihl() {
        let ip = ipv4_udp(&[1, 1, 1, 0, 7, 4, 0, 0], 0x4000, 17, b"abc");
        expect_udp(parse(LinkType::RAW, &ip), b"abc");
    }

    #[test]
    fn ethernet_padding_is_trimmed_by_total_length() {
        let mut f = vec![0u8; 12];
        f.extend_from_slice(&ETHERTYPE_IPV4.to_be_bytes());
        f.extend(ipv4_udp(&[], 0, 17, b"x"));
        f.extend_from_slice(&[0xAA; 12]);
        expect_udp(parse(LinkType::ETHERNET, &f), b"x");
    }

    #[test]
    fn stacked_vlan_tags() {
        let mut f = vec![0u8; 12];
        f.extend_from_slice(&ETHERTYPE_QINQ.to_be_bytes());
        f.extend_from_slice(&[0, 10]);
        f.extend_from_slice(&ETHERTYPE_VLAN.to_be_bytes());
        f.extend_from_slice(&[0, 20]);
        f.extend_from_slice(&ETHERTYPE_IPV4.to_be_bytes());
        f.extend(ipv4_udp(&[], 0, 17, b"vlan"));
        expect_udp(parse(LinkType::ETHERNET, &f), b"vlan");
        // Cut inside the inner tag.
        assert_eq!(
            parse(LinkType::ETHERNET, &f[..20]),
            Frame::Skip(SkipReason::Truncated)
        );
    }

    #[test]
    fn fragments_non_udp_and_bad_lengths_are_classified() {
        let first = ipv4_udp(&[], 0x2000, 17, b"a");
        assert_eq!(
            parse(LinkType::RAW, &first),
            Frame::Skip(SkipReason::Fragment)
        );
        let later = ipv4_udp(&[], 0x0010, 17, b"a");
        assert_eq!(
            parse(LinkType::RAW, &later),
            Frame::Skip(SkipReason::Fragment)
        );
        let tcp = ipv4_udp(&[], 0, 6, b"a");
        assert_eq!(parse(LinkType::RAW, &tcp), Frame::Skip(SkipReason::NonUdp));
        let full = ipv4_udp(&[], 0, 17, b"abcdef");
        assert_eq!(
            parse(LinkType::RAW, &full[..full.len() - 1]),
            Frame::Skip(SkipReason::Truncated)
        );
        let mut long_udp = full.clone();
        long_udp[24..26].copy_from_slice(&100u16.to_be_bytes());
        assert_eq!(
            parse(LinkType::RAW, &long_udp),
            Frame::Skip(SkipReason::Malformed)
        );
        let mut short_udp = full;
        short_udp[24..26].copy_from_slice(&7u16.to_be_bytes());
        assert_eq!(
            parse(LinkType::RAW, &short_udp),
            Frame::Skip(SkipReason::Malformed)
        );
    }

    #[test]
    fn cooked_null_and_ipv6() {
        let ip = ipv4_udp(&[], 0, 17, b"sll");
        let mut sll = vec![0u8; 14];
        sll.extend_from_slice(&ETHERTYPE_IPV4.to_be_bytes());
        sll.extend_from_slice(&ip);
        expect_udp(parse(LinkType::LINUX_SLL, &sll), b"sll");
        let mut sll2 = ETHERTYPE_IPV4.to_be_bytes().to_vec();
        sll2.extend_from_slice(&[0u8; 18]);
        sll2.extend_from_slice(&ip);
        expect_udp(parse(LinkType::LINUX_SLL2, &sll2), b"sll");
        for family in [2u32.to_le_bytes(), 2u32.to_be_bytes()] {
            let mut null = family.to_vec();
            null.extend_from_slice(&ip);
            expect_udp(parse(LinkType::NULL, &null), b"sll");
        }
        let mut v6 = vec![0u8; 12];
        v6.extend_from_slice(&ETHERTYPE_IPV6.to_be_bytes());
        v6.extend_from_slice(&[0x60; 40]);
        assert_eq!(
            parse(LinkType::ETHERNET, &v6),
            Frame::Skip(SkipReason::Ipv6)
        );
        assert_eq!(
            parse(LinkType(147), &ip),
            Frame::Skip(SkipReason::UnknownLink)
        );
    }
}
