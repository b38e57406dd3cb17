<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
<profiles>
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>tls_client</transport_id>
      <type>TCPv4</type>
      <tls>
        <private_key_file>CERTS/client.key</private_key_file><cert_chain_file>CERTS/client.crt</cert_chain_file><verify_file>CERTS/ca.crt</verify_file>
        <verify_mode><verify>VERIFY_PEER</verify></verify_mode>
        <options><option>DEFAULT_WORKAROUNDS</option><option>SINGLE_DH_USE</option><option>NO_SSLV2</option><option>NO_SSLV3</option></options>
      </tls>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="tls_client" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>tls_client</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin><initialPeersList><locator><tcpv4><address>127.0.0.1</address><physical_port>26100</physical_port><port>23160</port></tcpv4></locator></initialPeersList></builtin>
    </rtps>
  </participant>
</profiles>
</dds>
