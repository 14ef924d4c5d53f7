//! The agent as a node on a ROS 2 graph, speaking DDS natively (`ros2-client` on RustDDS): no
//! ROS installation on the agent's side. Topic names follow ROS 2's conventions (`rt/` prefix,
//! types `pkg::msg::dds_::Name_`, both written by `ros2-client`), and QoS follows REP 2003:
//! a sensor's data is published reliable (so that reliable and best-effort subscribers alike
//! get it) and taken best effort.

pub mod convert;
pub mod msgs;

#[cfg(test)]
mod tests {
    #[test]
    fn dds_names_read_as_ros_2_writes_them() {
        assert_eq!(super::ros_topic("rt/robot1/scan"), "/robot1/scan");
        assert_eq!(
            super::ros_type("sensor_msgs::msg::dds_::LaserScan_"),
            "sensor_msgs/msg/LaserScan"
        );
    }
}

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Commands and state, and sensor data as a driver publishes it (REP 2003): reliable, the
/// latest few kept.
pub const RELIABLE: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::DEFAULT)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

/// The map (REP 2003's map QoS): reliable and transient local, the latest kept, so that an
/// RViz or Nav2 started late is handed the map at once.
pub const MAP: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::DEFAULT)
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 1 });

/// Keyframes' clouds: reliable and transient local, the latest few kept, so that a viewer
/// started late is handed the newest clouds at once (each is some 300 kB).
pub const KEYFRAMES: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::DEFAULT)
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 20 });

/// `/tf_static` as a subscriber takes it: reliable and transient local, so that the transforms
/// a robot's state publisher sent once, long before the agent joined, are handed to it.
pub const STATIC_TRANSFORMS: QosProfile = QosProfile::subscription_default()
    .reliability_reliable(WhenFull::DEFAULT)
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 100 });

/// Sensor data as a subscriber takes it (REP 2003): best effort, so that a best-effort driver
/// and a reliable one alike serve it, and only the latest few kept (old scans are no use).
pub const SENSOR_DATA: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 5 });

/// A ROS 2 topic could not be set up.
#[derive(Debug, thiserror::Error)]
#[error("ROS 2: {what}: {why}")]
pub struct Ros2Error {
    /// What was being set up (a topic, the node).
    pub what: String,
    /// Why it failed.
    pub why: String,
}

fn failed(what: impl Into<String>) -> impl FnOnce(String) -> Ros2Error {
    let what = what.into();
    move |why| Ros2Error { what, why }
}

/// One node: its DDS participant, and the thread that answers the ROS 2 graph's questions
/// (discovery, parameters).
pub struct Ros2Node {
    node: Node,
    namespace: String,
    /// The graph as discovered, and the (DDS topic, DDS type) of each topic the node reads.
    types: TypeWatch,
}

/// Watches the graph for publishers of another type under a name the node reads (a driver
/// that publishes `PointCloud2` on `scan`): DDS never matches them, so the topic would only
/// seem quiet.
#[derive(Clone)]
pub struct TypeWatch {
    participant: rustdds::DomainParticipant,
    read: Vec<(String, String)>,
}

/// A publisher of another type under a topic the node reads.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WrongType {
    /// The topic, as ROS 2 names it (`/scan`).
    pub topic: String,
    /// The type it publishes (`sensor_msgs/msg/PointCloud2`).
    pub found: String,
    /// The type read (`sensor_msgs/msg/LaserScan`).
    pub expected: String,
    /// The publisher (its DDS GUID), to tell one from another.
    pub writer: String,
}

impl TypeWatch {
    /// The publishers on the graph now whose type is not the one read under their topic.
    pub fn wrong_types(&self) -> Vec<WrongType> {
        self.participant
            .discovered_writers()
            .into_iter()
            .filter_map(|w| {
                let t = &w.publication_topic_data;
                let (_, expected) = self.read.iter().find(|(topic, _)| *topic == t.topic_name)?;
                (*expected != t.type_name).then(|| WrongType {
                    topic: ros_topic(&t.topic_name),
                    found: ros_type(&t.type_name),
                    expected: ros_type(expected),
                    writer: format!("{:?}", w.writer_proxy.remote_writer_guid),
                })
            })
            .collect()
    }
}

/// A DDS topic name as ROS 2 names it: `rt/robot1/scan` is `/robot1/scan`.
fn ros_topic(dds: &str) -> String {
    dds.strip_prefix("rt").unwrap_or(dds).to_string()
}

/// A DDS type name as ROS 2 names it: `sensor_msgs::msg::dds_::LaserScan_` is
/// `sensor_msgs/msg/LaserScan`.
fn ros_type(dds: &str) -> String {
    dds.replace("::dds_::", "::")
        .trim_end_matches('_')
        .replace("::", "/")
}

impl Ros2Node {
    /// Joins DDS domain `domain_id` as node `name` in `namespace` (`/` or `/robot1`).
    pub fn open(name: &str, namespace: &str, domain_id: u16) -> Result<Self, Ros2Error> {
        let context = Context::with_options(ContextOptions::new().domain_id(domain_id))
            .map_err(|e| failed("the DDS participant")(e.to_string()))?;
        let node_name = NodeName::new(namespace, name)
            .map_err(|e| failed(format!("node name {namespace}{name}"))(e.to_string()))?;
        let mut node = context
            .new_node(node_name, NodeOptions::new().enable_rosout(true))
            .map_err(|e| failed("the node")(e.to_string()))?;
        let spinner = node
            .spinner()
            .map_err(|e| failed("the node's spinner")(e.to_string()))?;
        std::thread::Builder::new()
            .name("ros2 spinner".into())
            .spawn(move || {
                if let Err(e) = futures::executor::block_on(spinner.spin()) {
                    eprintln!("ROS 2 spinner stopped: {e}");
                }
            })
            .map_err(|e| failed("the spinner's thread")(e.to_string()))?;
        Ok(Self {
            node,
            namespace: namespace.to_string(),
            types: TypeWatch {
                participant: context.domain_participant(),
                read: Vec::new(),
            },
        })
    }

    /// A watch on the graph for publishers of another type under the topics read so far.
    pub fn type_watch(&self) -> TypeWatch {
        self.types.clone()
    }

    /// `topic` resolved as ROS 2 resolves it: a relative name is in the node's namespace.
    /// (`camera/color/image_raw` in `/robot1` is `/robot1/camera/color/image_raw`).
    fn name(&self, topic: &str) -> Result<Name, Ros2Error> {
        let absolute = if topic.starts_with('/') {
            topic.to_string()
        } else {
            format!("{}/{topic}", self.namespace.trim_end_matches('/'))
        };
        Name::parse(&absolute).map_err(|e| failed(format!("topic name {topic}"))(e.to_string()))
    }

    /// The DDS topic of `package/msg/type_name` named `topic`.
    fn topic(
        &self,
        topic: &str,
        package: &str,
        type_name: &str,
        qos: &QosProfile,
    ) -> Result<rustdds::Topic, Ros2Error> {
        self.node
            .create_topic(
                &self.name(topic)?,
                MessageTypeName::new(package, type_name),
                qos,
            )
            .map_err(|e| failed(format!("topic {topic}"))(e.to_string()))
    }

    /// A publisher of `package/msg/type_name` on `topic`.
    pub fn publisher<M: Serialize>(
        &mut self,
        topic: &str,
        package: &str,
        type_name: &str,
        qos: &QosProfile,
    ) -> Result<Publisher<M>, Ros2Error> {
        let t = self.topic(topic, package, type_name, qos)?;
        self.node
            .create_publisher(&t, None)
            .map_err(|e| failed(format!("publisher on {topic}"))(e.to_string()))
    }

    /// A subscription to `package/msg/type_name` on `topic`.
    pub fn subscription<M: DeserializeOwned + 'static>(
        &mut self,
        topic: &str,
        package: &str,
        type_name: &str,
        qos: &QosProfile,
    ) -> Result<Subscription<M>, Ros2Error> {
        let t = self.topic(topic, package, type_name, qos)?;
        self.types.read.push((
            rustdds::TopicDescription::name(&t),
            MessageTypeName::new(package, type_name).dds_msg_type(),
        ));
        self.node
            .create_subscription(&t, Some(qos.clone()))
            .map_err(|e| failed(format!("subscription to {topic}"))(e.to_string()))
    }
}
