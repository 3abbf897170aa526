//! tf2_msgs/TFMessage.

use crate::cdr::CdrWriter;
use crate::geometry_msgs::TransformStamped;
use crate::message::{ros_message, CdrEncode};
use crate::schema;

/// tf2_msgs/msg/TFMessage.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

ros_message!(TFMessage, "tf2_msgs", "TFMessage", schema::TF_MESSAGE);

impl CdrEncode for TFMessage {
    fn write_cdr(&self, w: &mut CdrWriter<'_>) {
        w.seq_len(self.transforms.len());
        for t in &self.transforms {
            t.write_cdr(w);
        }
    }
}
