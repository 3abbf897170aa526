//! The errors of starting the DDS output.

/// Why the DDS participant or one of its endpoints could not start.
#[derive(Debug, thiserror::Error)]
pub enum DdsError {
    /// `domain_id` above the largest whose RTPS ports fit in 16 bits.
    #[error("domain_id {0} is out of range (0..={max})", max = crate::config::MAX_DOMAIN_ID)]
    DomainId(u16),
    /// No network interface of that name, or one without an IPv4 address.
    #[error("network interface `{name}`: {reason}")]
    Interface {
        /// The interface asked for.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A ROS 2 name (topic, namespace, node) that ROS 2 would reject.
    #[error("ROS 2 name `{name}`: {reason}")]
    Name {
        /// The name.
        name: String,
        /// The rule it breaks.
        reason: String,
    },
    /// RustDDS could not create the participant, a topic or an endpoint.
    #[error("{what}: {reason}")]
    Dds {
        /// What was being created.
        what: String,
        /// RustDDS's error, as text (its error types are not `Send + Sync`
        /// in every version).
        reason: String,
    },
    /// The publishing or subscribing thread could not be started.
    #[error("starting the {0} thread")]
    Thread(&'static str, #[source] std::io::Error),
}

impl DdsError {
    pub(crate) fn dds(what: impl Into<String>, e: impl std::fmt::Debug) -> DdsError {
        DdsError::Dds {
            what: what.into(),
            reason: format!("{e:?}"),
        }
    }
}
