<?xml version="1.0" encoding="UTF-8"?>
<!-- The cell's Fast DDS profiles (mira_common.dds_profiles says why). Only the publisher profile
     named "service" is set: rmw_fastrtps applies it to every service's response writer. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <publisher profile_name="service">
      <qos>
        <reliability>
          <!-- how long a response waits for its client's reader to be matched (default 100 ms) -->
          <max_blocking_time>
            <sec>5</sec>
            <nanosec>0</nanosec>
          </max_blocking_time>
        </reliability>
      </qos>
    </publisher>
  </profiles>
</dds>
