//! A learner's `progress` service: one publisher (the learner), any number of subscribers
//! (the launcher, monitors), the last report kept for late subscribers.

use crate::error::{Error, try_ipc};
use crate::node::{open_repairing, service_name, wait_until_free};
use crate::{Ipc, IpcNode};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use irle_common::services::Limits;
use std::fmt::Debug;

/// The publishing side of a learner's `progress` service.
pub struct ProgressPublisher<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    factory: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
}

fn open_publish_subscribe<T: Debug + ZeroCopySend + Copy + 'static>(
    node: &IpcNode,
    name: &str,
    limits: Limits,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>, Error> {
    let service = service_name(name)?;
    open_repairing(
        node,
        name,
        MessagingPattern::PublishSubscribe,
        "opening publish-subscribe service",
        || {
            node.service_builder(&service)
                .publish_subscribe::<T>()
                .max_publishers(2)
                .max_subscribers(limits.max_clients)
                .max_nodes(limits.max_nodes)
                .history_size(1)
                .subscriber_max_buffer_size(16)
                .open_or_create()
        },
    )
}

impl<T: Debug + ZeroCopySend + Copy + 'static> ProgressPublisher<T> {
    /// Opens (or creates) the service `name` and becomes its publisher.
    pub fn create(node: &IpcNode, name: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_publish_subscribe::<T>(node, name, limits)?;
        wait_until_free(node, name, || {
            factory.dynamic_config().number_of_publishers() > 0
        })?;
        let publisher = try_ipc!(
            factory.publisher_builder().create(),
            "creating a publisher of {name}"
        );
        Ok(Self { publisher, factory })
    }

    /// Publishes one message to every subscriber.
    pub fn publish(&self, message: T) -> Result<(), Error> {
        try_ipc!(self.publisher.send_copy(message), "publishing");
        Ok(())
    }

    /// How many subscribers are connected.
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }
}

/// The subscribing side of a `progress` service.
pub struct ProgressSubscriber<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    _factory: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> ProgressSubscriber<T> {
    /// Opens (or creates) the service `name` and subscribes to it.
    pub fn create(node: &IpcNode, name: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_publish_subscribe::<T>(node, name, limits)?;
        let subscriber = try_ipc!(
            factory.subscriber_builder().create(),
            "subscribing to {name}"
        );
        Ok(Self {
            subscriber,
            _factory: factory,
        })
    }

    /// Subscribes to `name` once no publisher is left on it (waiting up to [`IN_USE_GRACE`]),
    /// so nothing a process of an earlier run says while it ends is taken for this run's.
    pub fn create_fresh(node: &IpcNode, name: &str, limits: Limits) -> Result<Self, Error> {
        let factory = open_publish_subscribe::<T>(node, name, limits)?;
        wait_until_free(node, name, || {
            factory.dynamic_config().number_of_publishers() > 0
        })?;
        Self::create(node, name, limits)
    }

    /// The next message, if one is waiting.
    pub fn receive(&self) -> Result<Option<T>, Error> {
        Ok(try_ipc!(self.subscriber.receive(), "receiving progress")
            .map(|sample| *sample.payload()))
    }
}
