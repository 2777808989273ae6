<?xml version="1.0" encoding="UTF-8"?>
<!-- The cell's Fast DDS profiles (mira_common.dds_profiles says why): the publisher profile
     named "service", which rmw_fastrtps applies to every service's response writer, and a
     shorter liveliness lease for every participant. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="cell_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <!-- a process killed without a goodbye leaves the graph after this (default 20 s) -->
            <leaseDuration>
              <sec>4</sec>
              <nanosec>0</nanosec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>1</sec>
              <nanosec>0</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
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
