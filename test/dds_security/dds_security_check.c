/* dds_security_check: one Cyclone DDS participant with (or without) an enclave of an SROS2 keystore
 * writes or reads one DDS topic, and reports what DDS Security let it do (test_dds_security.py).
 *
 *   dds_security_check PLUGINS KEYSTORE ENCLAVE|- DOMAIN pub|sub TOPIC SECONDS
 *
 * PLUGINS: the directory of Cyclone's libdds_security_{auth,ac,crypto}.so. The enclave's files are
 * given as the dds.sec.* participant properties of the DDS Security specification.
 * Prints one line: "refused participant|topic|writer|reader" or "created matched=N received=M".
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "dds/dds.h"
#include "Probe.h"

static void property(dds_qos_t *qos, const char *name, const char *dir, const char *file)
{
  char value[4096];
  snprintf(value, sizeof value, "%s%s%s", dir, *dir ? "/" : "", file);
  dds_qset_prop(qos, name, value);
}

static void security(dds_qos_t *qos, const char *plugins, const char *keystore, const char *enclave)
{
  char folder[4096], uri[4096];
  snprintf(folder, sizeof folder, "%s/enclaves%s", keystore, enclave);
  snprintf(uri, sizeof uri, "file:%s", folder);
  property(qos, "dds.sec.auth.library.path", plugins, "libdds_security_auth.so");
  dds_qset_prop(qos, "dds.sec.auth.library.init", "init_authentication");
  dds_qset_prop(qos, "dds.sec.auth.library.finalize", "finalize_authentication");
  property(qos, "dds.sec.crypto.library.path", plugins, "libdds_security_crypto.so");
  dds_qset_prop(qos, "dds.sec.crypto.library.init", "init_crypto");
  dds_qset_prop(qos, "dds.sec.crypto.library.finalize", "finalize_crypto");
  property(qos, "dds.sec.access.library.path", plugins, "libdds_security_ac.so");
  dds_qset_prop(qos, "dds.sec.access.library.init", "init_access_control");
  dds_qset_prop(qos, "dds.sec.access.library.finalize", "finalize_access_control");
  property(qos, "dds.sec.auth.identity_ca", uri, "identity_ca.cert.pem");
  property(qos, "dds.sec.auth.identity_certificate", uri, "cert.pem");
  property(qos, "dds.sec.auth.private_key", uri, "key.pem");
  property(qos, "dds.sec.access.permissions_ca", uri, "permissions_ca.cert.pem");
  property(qos, "dds.sec.access.governance", uri, "governance.p7s");
  property(qos, "dds.sec.access.permissions", uri, "permissions.p7s");
}

int main(int argc, char **argv)
{
  if (argc != 8) {
    fprintf(stderr, "usage: %s PLUGINS KEYSTORE ENCLAVE|- DOMAIN pub|sub TOPIC SECONDS\n", argv[0]);
    return 2;
  }
  const char *plugins = argv[1], *keystore = argv[2], *enclave = argv[3], *topic_name = argv[6];
  int publish = strcmp(argv[5], "pub") == 0;
  double seconds = atof(argv[7]);
  dds_qos_t *qos = dds_create_qos();
  if (strcmp(enclave, "-") != 0)
    security(qos, plugins, keystore, enclave);
  dds_entity_t participant = dds_create_participant((dds_domainid_t) atoi(argv[4]), qos, NULL);
  dds_delete_qos(qos);
  if (participant < 0) { printf("refused participant\n"); return 0; }
  dds_entity_t topic = dds_create_topic(participant, &Probe_desc, topic_name, NULL, NULL);
  if (topic < 0) { printf("refused topic\n"); dds_delete(participant); return 0; }
  dds_qos_t *reliable = dds_create_qos();
  dds_qset_reliability(reliable, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_entity_t endpoint = publish ? dds_create_writer(participant, topic, reliable, NULL)
                                  : dds_create_reader(participant, topic, reliable, NULL);
  dds_delete_qos(reliable);
  if (endpoint < 0) {
    printf("refused %s\n", publish ? "writer" : "reader");
    dds_delete(participant);
    return 0;
  }
  uint32_t matched = 0, received = 0;
  dds_time_t end = dds_time() + (dds_time_t) (seconds * 1e9);
  Probe sample = { .data = "socovs-dds-security-cleartext-marker" };   /* test_dds_security looks for it */
  while (dds_time() < end) {
    if (publish) {
      dds_publication_matched_status_t status;
      dds_get_publication_matched_status(endpoint, &status);
      if (status.current_count > matched) matched = status.current_count;
      dds_write(endpoint, &sample);
    } else {
      dds_subscription_matched_status_t status;
      dds_get_subscription_matched_status(endpoint, &status);
      if (status.current_count > matched) matched = status.current_count;
      void *samples[1] = { NULL };
      dds_sample_info_t info[1];
      int n = dds_take(endpoint, samples, info, 1, 1);
      if (n > 0 && info[0].valid_data) received++;
      if (n > 0) dds_return_loan(endpoint, samples, n);
    }
    dds_sleepfor(DDS_MSECS(20));
  }
  printf("created matched=%u received=%u\n", matched, received);
  dds_delete(participant);
  return 0;
}
