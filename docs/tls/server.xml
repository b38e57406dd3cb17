<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
<profiles>
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>tls_server</transport_id>
      <type>TCPv4</type>
      <listening_ports><port>26100</port></listening_ports>
      <tls>
        <private_key_file>CERTS/server.key</private_key_file>
        <cert_chain_file>CERTS/server.crt</cert_chain_file>
        <tmp_dh_file>CERTS/dh.pem</tmp_dh_file>
        <verify_file>CERTS/ca.crt</verify_file>
        <verify_mode><verify>VERIFY_FAIL_IF_NO_PEER_CERT</verify><verify>VERIFY_PEER</verify></verify_mode>
        <options><option>DEFAULT_WORKAROUNDS</option><option>SINGLE_DH_USE</option><option>NO_SSLV2</option><option>NO_SSLV3</option></options>
      </tls>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="tls_server" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>tls_server</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
</dds>
