apiVersion: 1
providers:
  - name: emcluster_dist
    folder: emcluster_dist
    type: file
    disableDeletion: true
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards
