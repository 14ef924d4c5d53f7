//! ROS 2 bags: MCAP files whose messages are CDR-encoded ROS 2 types, so a team's own
//! recordings of `sensor_msgs/msg/LaserScan` and `nav_msgs/msg/Odometry` run through our SLAM.

pub mod bag;
pub mod cdr;
pub mod laser_log;
pub mod msgs;
