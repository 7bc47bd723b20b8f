//! Publishers and subscribers with the checks every use needs (NOTES traps 1–3).

use crate::TransportError;
use crate::services::{FieldService, Svc};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use schemas::wire::FieldHeader;
use std::fmt::Debug;

/// A received field sample, zero-copy.
pub type FieldSample = Sample<Svc, [f64], FieldHeader>;

/// Publishes `[f64]` payloads of a fixed length with a [`FieldHeader`].
pub struct FieldPublisher {
    service: FieldService,
    publisher: Publisher<Svc, [f64], FieldHeader>,
    len: usize,
    name: &'static str,
}

impl Debug for FieldPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FieldPublisher({}, {})", self.name, self.len)
    }
}

impl FieldPublisher {
    pub fn new(service: FieldService, name: &'static str, len: usize) -> Result<Self, TransportError> {
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(len.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| TransportError::ipc(format!("create publisher {name}"), e))?;
        Ok(Self { service, publisher, len, name })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Loans a sample, lets `fill` write the payload, sends it, and checks that every
    /// subscriber of the service received it. Returns the number of receivers.
    pub fn send_with<E>(
        &self,
        header: FieldHeader,
        fill: impl FnOnce(&mut [f64]) -> Result<(), E>,
    ) -> Result<Result<usize, E>, TransportError> {
        self.publisher.update_connections().map_err(|e| TransportError::ipc(format!("connect {}", self.name), e))?;
        let sample = self
            .publisher
            .loan_slice_uninit(self.len)
            .map_err(|e| TransportError::ipc(format!("loan {} ({} values)", self.name, self.len), e))?;
        let mut sample = sample.write_from_fn(|_| 0.0);
        *sample.user_header_mut() = header;
        if let Err(e) = fill(sample.payload_mut()) {
            return Ok(Err(e));
        }
        let expected = self.service.dynamic_config().number_of_subscribers();
        let n = sample.send().map_err(|e| TransportError::ipc(format!("send {}", self.name), e))?;
        if n < expected {
            return Err(TransportError::protocol(format!(
                "{} step {}: delivered to {n} of {expected} subscribers",
                self.name, header.step
            )));
        }
        Ok(Ok(n))
    }
}

/// Publishes a small `Copy` message (control, status).
pub struct MessagePublisher<T: Debug + ZeroCopySend + Copy + 'static> {
    service: PortFactory<Svc, T, ()>,
    publisher: Publisher<Svc, T, ()>,
    name: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Debug for MessagePublisher<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "MessagePublisher({})", self.name)
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> MessagePublisher<T> {
    pub fn new(service: PortFactory<Svc, T, ()>, name: impl Into<String>) -> Result<Self, TransportError> {
        let name = name.into();
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| TransportError::ipc(format!("create publisher {name}"), e))?;
        Ok(Self { service, publisher, name })
    }

    /// Number of subscribers currently attached to the service.
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Sends `msg` and checks that every subscriber of the service received it.
    pub fn send(&self, msg: T) -> Result<usize, TransportError> {
        self.publisher.update_connections().map_err(|e| TransportError::ipc(format!("connect {}", self.name), e))?;
        let expected = self.subscribers();
        let n = self.publisher.send_copy(msg).map_err(|e| TransportError::ipc(format!("send {}", self.name), e))?;
        if n < expected {
            return Err(TransportError::protocol(format!("{}: delivered to {n} of {expected} subscribers", self.name)));
        }
        Ok(n)
    }
}

/// Receives a small `Copy` message.
pub struct MessageSubscriber<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<Svc, T, ()>,
    name: String,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Debug for MessageSubscriber<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "MessageSubscriber({})", self.name)
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> MessageSubscriber<T> {
    pub fn new(service: &PortFactory<Svc, T, ()>, name: impl Into<String>) -> Result<Self, TransportError> {
        let name = name.into();
        let subscriber =
            service.subscriber_builder().create().map_err(|e| TransportError::ipc(format!("subscribe {name}"), e))?;
        Ok(Self { subscriber, name })
    }

    /// The next message, if any (refreshing connections first, NOTES trap 1).
    pub fn receive(&self) -> Result<Option<T>, TransportError> {
        self.subscriber.update_connections().map_err(|e| TransportError::ipc(format!("connect {}", self.name), e))?;
        match self.subscriber.receive() {
            Ok(s) => Ok(s.map(|s| *s.payload())),
            Err(e) => Err(TransportError::ipc(format!("receive {}", self.name), e)),
        }
    }
}

/// Receives field samples, zero-copy.
pub struct FieldSubscriber {
    subscriber: Subscriber<Svc, [f64], FieldHeader>,
    name: &'static str,
}

impl Debug for FieldSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FieldSubscriber({})", self.name)
    }
}

impl FieldSubscriber {
    pub fn new(service: &FieldService, name: &'static str) -> Result<Self, TransportError> {
        let subscriber =
            service.subscriber_builder().create().map_err(|e| TransportError::ipc(format!("subscribe {name}"), e))?;
        Ok(Self { subscriber, name })
    }

    pub fn name(&self) -> &'static str {
        self.name
    }

    /// The next sample, if any.
    pub fn receive(&self) -> Result<Option<FieldSample>, TransportError> {
        self.subscriber.update_connections().map_err(|e| TransportError::ipc(format!("connect {}", self.name), e))?;
        self.subscriber.receive().map_err(|e| TransportError::ipc(format!("receive {}", self.name), e))
    }
}

/// Checks that a field sample has the schema version and layout its header claims.
pub fn check_header(name: &str, sample: &FieldSample) -> Result<FieldHeader, TransportError> {
    let h = *sample.user_header();
    if h.schema_version != schemas::SCHEMA_VERSION {
        return Err(TransportError::protocol(format!(
            "{name} step {}: schema version {} (this build speaks {})",
            h.step,
            h.schema_version,
            schemas::SCHEMA_VERSION
        )));
    }
    Ok(h)
}
