from emcluster_dist.cli import main

raise SystemExit(main())
