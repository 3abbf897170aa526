//! V4L2 camera driver (see issue 3). Placeholder until the driver lands.
