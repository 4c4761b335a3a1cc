from ail.bench.suite import main

main()
