<?xml version="1.0" encoding="UTF-8" ?>
<!-- The graph's Fast DDS transports (set by perimeter_nodes.ros.transport unless the environment
     names its own profile). Fast DDS's default shared-memory segment (512 KiB) is smaller than one
     VGA image, so such messages fall back to UDP loopback, fragmented into 64 KiB datagrams; a
     64 MiB segment carries frames up to 1280x720 in one piece between the graph's processes. UDP
     stays for discovery and for peers on other hosts. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <transport_descriptors>
        <transport_descriptor>
            <transport_id>perimeter_shm</transport_id>
            <type>SHM</type>
            <segment_size>67108864</segment_size>
        </transport_descriptor>
        <transport_descriptor>
            <transport_id>perimeter_udp</transport_id>
            <type>UDPv4</type>
        </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="perimeter_participant" is_default_profile="true">
        <rtps>
            <useBuiltinTransports>false</useBuiltinTransports>
            <userTransports>
                <transport_id>perimeter_shm</transport_id>
                <transport_id>perimeter_udp</transport_id>
            </userTransports>
        </rtps>
    </participant>
</profiles>
